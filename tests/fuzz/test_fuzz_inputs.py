"""Fuzzing the CLI with every input format and hostile option values (issue 17, item 4).

Each example runs ``planecal`` in a forked child (``harness.run_cli``) and checks: exit 0 or
2 (1 only where documented), no traceback, one line on exit 2, no Python warning reaching
main(), bounded CPU time (the child is killed past it) and added memory, inputs unchanged,
nothing written on exit 2, the outputs read back. ``make test`` runs a fixed budget
(derandomized, about 80 examples); ``make fuzz`` sets ``PLANECAL_FUZZ_EXAMPLES``.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import pytest
from harness import fuzz, puma_touch_csv, run_cli, warm
from hypothesis import given
from hypothesis import strategies as st
from strategies import (
    FLOAT_VALUES,
    GRID_VALUES,
    INT_VALUES,
    aliased_yaml,
    mutated_lines,
    point_csvs,
    result_docs,
    urdf_texts,
    yaml_texts,
)

from planecal.output.robotfile import EXPORT_FORMATS
from planecal.robot.builtin import builtin_text

MAX_SECONDS = 30.0
"""CPU seconds of one run (the child is killed past it: a hang)."""
MONTECARLO_SECONDS = 90.0
"""montecarlo --plane-noise-mm 100 refuses (grid targets pushed out of reach by the 100 mm
endpoint noise) only after 200 IK tilts per target: 28.7 s of CPU measured (load 18), above
the 30 s of the other runs; its time estimate (PLANECAL_MAX_SECONDS) does not count these."""
MAX_MB = 600.0  # memory one run adds (harness.run_cli: peak RSS over the RSS at the fork)


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    from planecal.robot.load import load_description
    from planecal.robot.urdf import description_to_urdf

    warm()
    d = tmp_path_factory.mktemp("fuzzbase")
    (d / "touches.csv").write_text(puma_touch_csv(7))
    (d / "model.yaml").write_text(builtin_text("puma560"))
    (d / "ur5.yaml").write_text(builtin_text("ur5"))
    (d / "robot.urdf").write_text(description_to_urdf(load_description("ur5")))
    (d / "urdf.yaml").write_text("name: ur5 urdf\nframe: base\nurdf: robot.urdf\n"
                                 "base_link: base_link\ntip_link: link_6\ntool: [15, 0, 100]\n")
    (d / "planes.yaml").write_text("- {label: table, z: 150, region: [300, 200]}\n"
                                   "- {label: wall, point: [500, 0, 400], normal: [1, 0, 0]}\n")
    assert run_cli(["simulate", "--robot", "puma560", "--measure", "points", "--points", "30",
                    "--seed", "8", "--out", d / "points.csv"]).code == 0
    # the unmodified inputs: clean runs (no Python warning: run_cli checks it; calibrate's
    # statements about these touches, the scale and three outliers, are legitimate)
    for argv, inputs in (
            (["calibrate", "--robot", "puma560", "--data", d / "touches.csv", "--fix", "a2",
              "--plane-noise-mm", "0.25", "--outliers", "report", "--out", d / "RESULT.json"],
             [d / "touches.csv"]),
            (["accuracy", "--robot", "puma560", "--points", d / "points.csv", "--quiet"],
             [d / "points.csv"]),
            (["simulate", "--robot", "ur5", "--planes", d / "planes.yaml", "--grid", "2x2",
              "--random", "1", "--out", d / "planes_touches.csv"], [d / "planes.yaml"])):
        o = run_cli(argv, inputs)
        assert o.code == 0 and (o.err == "" or argv[0] == "calibrate"), o.err
    return d


def _case(base_dir: Path, name: str, text: str) -> Path:
    d = Path(tempfile.mkdtemp(prefix="case_", dir=base_dir))
    p = d / name
    p.write_bytes(text.encode("utf-8", errors="surrogatepass"))
    return p


def test_fuzz_touch_csv(base):
    text = (base / "touches.csv").read_text()

    @fuzz(12)
    @given(mutated_lines(text), st.sampled_from(["calibrate", "calibrate --auto-fix",
                                                 "observability"]))
    def check(csv, command):
        p = _case(base, "t.csv", csv)
        argv = ([*command.split(), "--robot", "puma560", "--data", p, "--fix", "a2"]
                + (["--plane-noise-mm", "0.25", "--out", p.parent / "R.json", "--model-out",
                    p.parent / "M.yaml"] if command.startswith("calibrate") else ["--quiet"]))
        run_cli(argv, [p], max_seconds=MAX_SECONDS, max_mb=MAX_MB)

    check()


def _touches_or_error(path: Path):
    """(theta, plane, pose, points, lines) of ``read_touches``, or its error line."""
    from planecal.data import io as pio

    try:
        t = pio.read_touches(path)
    except Exception as err:  # the message is compared
        return type(err).__name__ + ": " + str(err)
    return (t.theta.tobytes(), t.plane, t.pose,
            None if t.points is None else t.points.tobytes(), t.lines)


def test_fuzz_touch_csv_parsers_agree(base, tmp_path, monkeypatch):
    """pyarrow's reader, numpy's and the exact row-by-row path read every mutated touch CSV
    alike: the same readings bit for bit, labels and lines, or the same one-line error (a
    C parser declines what it does not read, and the exact path then names the line)."""
    pytest.importorskip("pyarrow", reason="pyarrow (the fast extra) is not installed")
    from planecal.data import io as pio

    text = (base / "touches.csv").read_text()
    rows = text.splitlines()
    head = next(i for i, r in enumerate(rows) if r.startswith("q1"))
    labelled = "\n".join(rows[:head] + ["plane," + rows[head]]
                          + [f"{('table', 'wall', ' side ')[k % 3]},{r}"
                             for k, r in enumerate(rows[head + 1:])]) + "\n"
    for t in (text, labelled):  # the unmutated files take the pyarrow path
        _, header, start = pio._header_of(t)
        cols = header.split(",")
        assert pio._parse_arrow(t, start, cols, [c for c in cols if c == "plane"]) is not None
    path = tmp_path / "t.csv"
    exact_path, loadtxt = pio._read_touches_fast, pio._parse_loadtxt

    @fuzz(150)
    @given(st.sampled_from([text, labelled]).flatmap(mutated_lines))
    def check(csv):
        path.write_bytes(csv.encode("utf-8", errors="surrogatepass"))
        got = []
        for fast, parse_loadtxt, size in ((lambda *a: None, loadtxt, 0),  # exact
                                          (exact_path, loadtxt, 10**12),  # numpy
                                          (exact_path, lambda *a: None, 0)):  # pyarrow
            monkeypatch.setattr(pio, "_read_touches_fast", fast)
            monkeypatch.setattr(pio, "_parse_loadtxt", parse_loadtxt)
            monkeypatch.setattr(pio, "ARROW_BYTES", size)
            got.append(_touches_or_error(path))
        assert got[1] == got[0]
        assert got[2] == got[0]

    check()


def test_fuzz_model_yaml(base):
    text = (base / "model.yaml").read_text()

    @fuzz(10)
    @given(yaml_texts(text), st.sampled_from(["observability", "simulate"]))
    def check(yml, command):
        p = _case(base, "m.yaml", yml)
        if command == "simulate":
            argv = ["simulate", "--robot", p, "--errors", "none", "--grid", "2x2", "--random",
                    "2", "--out", p.parent / "s.csv"]
        else:
            argv = ["observability", "--robot", p, "--data", base / "touches.csv", "--fix",
                    "a2", "--quiet"]
        run_cli(argv, [p, base / "touches.csv"], max_seconds=MAX_SECONDS, max_mb=MAX_MB)

    check()


def test_fuzz_description_yaml(base):
    text = (base / "ur5.yaml").read_text()

    @fuzz(8)
    @given(yaml_texts(text), st.sampled_from(["observability", "observability", "calibrate"]),
           st.sampled_from(EXPORT_FORMATS))
    def check(yml, command, fmt):
        p = _case(base, "d.yaml", yml)
        argv = [command, "--robot", p, "--data", base / "touches.csv"]
        export = p.parent / ("e.urdf" if fmt.startswith("urdf") else "e.yaml")
        argv += (["--quiet"] if command == "observability" else  # the export is read back
                 ["--no-guard", "--out", p.parent / "R.json", "--export", export,
                  "--export-format", fmt] + (["--ur-hash", "calib_26"] if fmt == "ur" else []))
        run_cli(argv, [p, base / "touches.csv"], max_seconds=MAX_SECONDS, max_mb=MAX_MB)

    check()


def test_fuzz_urdf(base):
    text = (base / "robot.urdf").read_text()
    desc = (base / "urdf.yaml").read_text()

    @fuzz(10)
    @given(urdf_texts(text), st.sampled_from(["observability", "calibrate"]))
    def check(xml, command):
        u = _case(base, "robot.urdf", xml)
        y = u.parent / "urdf.yaml"
        y.write_text(desc)
        argv = [command, "--robot", y, "--data", base / "touches.csv"]
        argv += (["--quiet"] if command == "observability" else
                 ["--out", u.parent / "R.json", "--export", u.parent / "out.urdf"])
        run_cli(argv, [u, y, base / "touches.csv"], max_seconds=MAX_SECONDS, max_mb=MAX_MB)

    check()


def test_fuzz_result_json(base):
    doc = json.loads((base / "RESULT.json").read_text())

    @fuzz(6)
    @given(result_docs(doc))
    def check(text):
        p = _case(base, "RESULT.json", text)
        run_cli(["report", p, "--out", p.parent / "rep", "--quiet"], [p],
                max_seconds=MAX_SECONDS, max_mb=MAX_MB, trace=False)

    check()


OPTIONS = {
    "simulate": [("--seed", INT_VALUES), ("--random", INT_VALUES), ("--grid", GRID_VALUES),
                 ("--plane-noise-mm", FLOAT_VALUES), ("--joint-noise-mrad", FLOAT_VALUES),
                 ("--points", INT_VALUES), ("--tilt-max-deg", FLOAT_VALUES),
                 ("--region-mm", ["-100,100,-100,100", "1,0,0,1", "nan,1,0,1", "1e300,2e300,0,1",
                                  "a", "1,2,3"]),
                 ("--errors", ["none", "table3", "random:1,1", "random:inf,1", "random:-1,1",
                               "random:", "bogus"]),
                 ("--measure", ["plane", "points", "x"])],
    "calibrate": [("--fix", ["a2", "a2=inf", "a2=nan", "a2=1e308", "a2=432.3", "zz", "a2=",
                             "d1", ",,,", "a2,a2"]),
                  ("--plane-noise-mm", FLOAT_VALUES), ("--method", ["nls", "ilm", "x"]),
                  ("--joint-noise-mrad", FLOAT_VALUES),
                  ("--prior-std", ["2,2", "inf,inf", "nan,1", "-1,2", "0,0", "1", "a2=0"])],
    "observability": [("--plane-noise-mm", FLOAT_VALUES), ("--seed", INT_VALUES),
                      ("--fix", ["a2", "a2=inf", "bogus"])],
    "plan": [("--count", INT_VALUES), ("--candidates", INT_VALUES), ("--seed", INT_VALUES)],
    "montecarlo": [("--trials", INT_VALUES), ("--jobs", INT_VALUES), ("--seed", INT_VALUES),
                   ("--plane-noise-mm", FLOAT_VALUES), ("--methods", ["nls", "x", ""])],
}
SMALL = {  # cheap settings so that a valid run stays short
    "simulate": ["--robot", "puma560", "--grid", "2x2", "--random", "1", "--points", "5"],
    "calibrate": ["--robot", "puma560", "--fix", "a2"],
    "observability": ["--robot", "puma560", "--quiet"],
    "plan": ["--robot", "puma560", "--count", "30", "--candidates", "60", "--quiet"],
    "montecarlo": ["--trials", "2", "--jobs", "1", "--methods", "nls", "--quiet"],
}


@st.composite
def option_runs(draw):
    cmd = draw(st.sampled_from(sorted(OPTIONS)))
    chosen = draw(st.lists(st.sampled_from(OPTIONS[cmd]), min_size=1, max_size=3,
                           unique_by=lambda o: o[0]))
    argv = [cmd, *SMALL[cmd]]
    for opt, values in chosen:
        argv += [opt, draw(st.sampled_from(values))]
    return argv


def test_fuzz_option_values(base):
    @fuzz(16)
    @given(option_runs())
    def check(argv):
        d = Path(tempfile.mkdtemp(prefix="opt_", dir=base))
        cmd = argv[0]
        if cmd in ("calibrate", "observability"):
            argv = [*argv, "--data", base / "touches.csv"]
        if cmd in ("simulate", "plan"):
            argv = [*argv, "--out", d / "out.csv"]
        if cmd == "calibrate":
            argv = [*argv, "--out", d / "R.json"]
        run_cli(argv, [base / "touches.csv"], max_mb=MAX_MB,
                max_seconds=MONTECARLO_SECONDS if cmd == "montecarlo" else MAX_SECONDS)

    check()


def test_fuzz_planes_yaml(base):
    """planes.yaml (issue 26): mutated lines and YAML aliases, through simulate and plan."""
    text = (base / "planes.yaml").read_text()

    @fuzz(6)  # plan costs about 2 s of CPU, simulate 0.5 s
    @given(st.one_of(yaml_texts(text), aliased_yaml(text)),
           st.sampled_from(["simulate", "simulate", "simulate", "plan"]))
    def check(yml, command):
        p = _case(base, "planes.yaml", yml)
        if command == "simulate":
            argv = ["simulate", "--robot", "ur5", "--planes", p, "--grid", "2x2", "--random",
                    "1", "--out", p.parent / "s.csv"]
        else:
            argv = ["plan", "--robot", "ur5", "--planes", p, "--count", "30", "--candidates",
                    "60", "--quiet", "--out", p.parent / "plan.csv"]
        run_cli(argv, [p], max_seconds=MAX_SECONDS, max_mb=MAX_MB)

    check()


def test_fuzz_yaml_aliases(base):
    """YAML aliases under every accepted key (issue 26: a billion laughs under tool: ran
    for minutes and gigabytes): laughs of every depth, recursive, shared and undefined."""
    texts = {name: (base / name).read_text() for name in ("model.yaml", "ur5.yaml",
                                                          "urdf.yaml", "planes.yaml")}

    @fuzz(8)
    @given(st.sampled_from(sorted(texts)).flatmap(
        lambda name: st.tuples(st.just(name), aliased_yaml(texts[name]))))
    def check(case):
        name, yml = case
        p = _case(base, name, yml)
        if name == "urdf.yaml":
            (p.parent / "robot.urdf").write_text((base / "robot.urdf").read_text())
        if name == "planes.yaml":
            argv = ["simulate", "--robot", "ur5", "--planes", p, "--grid", "2x2", "--random",
                    "1", "--out", p.parent / "s.csv"]
        else:
            argv = ["observability", "--robot", p, "--data", base / "touches.csv", "--quiet"]
            if name == "model.yaml":
                argv += ["--fix", "a2"]
        run_cli(argv, [p, base / "touches.csv"], max_seconds=MAX_SECONDS, max_mb=MAX_MB)

    check()


def test_fuzz_accuracy_points(base):
    """accuracy --points (issue 26): mutated CSVs and degenerate sets (few, repeated, equal
    or collinear points) are one line or a score; RESULT read back."""
    text = (base / "points.csv").read_text()

    @fuzz(8)
    @given(point_csvs(text))
    def check(csv):
        p = _case(base, "points.csv", csv)
        run_cli(["accuracy", "--robot", "puma560", "--points", p, "--out", p.parent / "a.json",
                 "--quiet"], [p], max_seconds=MAX_SECONDS, max_mb=MAX_MB)

    check()

