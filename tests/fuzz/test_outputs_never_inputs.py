"""No command can write one of its inputs (issue 17, item 5).

Every output option of every command is pointed at every input option's file: directly,
through a symlink, a hard link, a ``sub/..`` path, and for folder outputs as a folder that
holds the input under one of the output's file names. Each run must exit 2 with one line,
leave the input byte for byte unchanged (``run_cli`` checks), and write nothing.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from harness import run_cli, warm

from planecal.core.problem import Touches
from planecal.data.io import load_model, touches_to_csv
from planecal.robot.builtin import builtin_text

FOLDER_FILES = {"report": "singular_values.png", "calibrate --report": "report.html",
                "posestudy": "posestudy.csv"}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    from planecal.data.simulate import TouchPlan, simulate, true_robot
    from planecal.robot.load import load_description
    from planecal.robot.urdf import description_to_urdf

    warm()
    d = tmp_path_factory.mktemp("walk")
    nom = load_model("puma560")
    sim = simulate(true_robot(nom, "table3"), TouchPlan(grid=(4, 5), random=10),
                   np.random.default_rng(5), nominal=nom)
    csv = touches_to_csv(Touches(theta=sim.theta_read))
    (d / "touches.csv").write_text(csv)
    lines = csv.splitlines()
    (d / "test.csv").write_text("\n".join(lines[:1] + lines[-8:]) + "\n")
    (d / "model.yaml").write_text(builtin_text("puma560"))
    rng = np.random.default_rng(6)
    (d / "points.csv").write_text(touches_to_csv(Touches(
        theta=sim.theta_read[:12], points=rng.normal(scale=300.0, size=(12, 3)))))
    (d / "run.bag").write_bytes(b"#ROSBAG V2.0\n")  # only its path matters here
    (d / "true.yaml").write_text(builtin_text("puma560").replace("740", "741", 1))
    (d / "robot.urdf").write_text(description_to_urdf(load_description("ur5")))
    (d / "desc.yaml").write_text("name: u\nframe: base\nurdf: robot.urdf\nbase_link: "
                                 "base_link\ntip_link: link_6\ntool: [15, 0, 100]\n")
    o = run_cli(["calibrate", "--robot", "puma560", "--data", d / "touches.csv", "--fix", "a2",
                 "--out", d / "RESULT.json"], [d / "touches.csv"])
    assert o.code == 0, o.err
    return d


def commands(d: Path) -> list[tuple[str, list, dict, dict]]:
    """(name, base argv, {output option: kind}, {input option: path})."""
    t, m = d / "touches.csv", d / "model.yaml"
    return [
        ("simulate", ["simulate", "--robot", m, "--true", d / "true.yaml", "--grid", "2x2",
                      "--random", "0"], {"--out": "file", "--true-out": "file"},
         {"--robot": m, "--true": d / "true.yaml"}),
        ("simulate points", ["simulate", "--robot", m, "--measure", "points", "--poses", t],
         {"--out": "file", "--true-out": "file"}, {"--robot": m, "--poses": t}),
        ("calibrate", ["calibrate", "--robot", m, "--data", t, "--test", d / "test.csv",
                       "--fix", "a2", "--start", m],
         {"--out": "file", "--model-out": "file", "--report": "folder"},
         {"--robot": m, "--data": t, "--test": d / "test.csv"}),
        ("calibrate --export", ["calibrate", "--robot", d / "desc.yaml", "--data", t],
         {"--export": "file", "--out": "file", "--model-out": "file"},
         {"--robot": d / "desc.yaml", "--robot's urdf": d / "robot.urdf", "--data": t}),
        ("observability", ["observability", "--robot", m, "--data", t, "--fix", "a2"],
         {"--json": "file"}, {"--robot": m, "--data": t}),
        ("validate", ["validate", "--robot", m, "--fix", "a2", "--run", f"a={t}", "--run",
                      f"b={d / 'test.csv'}"], {"--json": "file"},
         {"--robot": m, "--run": t, "--run b": d / "test.csv"}),
        ("crosscheck", ["crosscheck", "--model", m, "--model", d / "true.yaml", "--data", t,
                        "--true", d / "true.yaml"], {"--json": "file"},
         {"--model": m, "--data": t, "--true": d / "true.yaml"}),
        ("select", ["select", "--robot", m, "--candidates", t, "--count", "25"],
         {"--out": "file"}, {"--robot": m, "--candidates": t}),
        ("plan", ["plan", "--robot", m, "--count", "25", "--candidates", "50"],
         {"--out": "file"}, {"--robot": m}),
        ("montecarlo", ["montecarlo", "--robot", m, "--trials", "2"], {"--json": "file"},
         {"--robot": m}),
        ("report", ["report", d / "RESULT.json"], {"--out": "folder"},
         {"RESULT.json": d / "RESULT.json"}),
        ("posestudy", ["posestudy", "--robot", m], {"--out": "folder"}, {"--robot": m}),
        ("plan --program", ["plan", "--robot", m, "--count", "25", "--candidates", "50",
                            "--program", "json"], {"--program-out": "file"}, {"--robot": m}),
        ("accuracy", ["accuracy", "--robot", m, "--points", d / "points.csv"],
         {"--out": "file"}, {"--robot": m, "--points": d / "points.csv"}),
        ("touches-from-bag", ["touches-from-bag", d / "run.bag", "--joints", "/joint_states",
                              "--trigger", "/probe"], {"--out": "file"},
         {"BAG": d / "run.bag"}),
    ]


def cases():
    """Parametrize lazily: the names only (the paths come from the fixture)."""
    out = []
    for name, _, outs, ins in commands(Path("/")):
        for o, kind in outs.items():
            for i in ins:
                for how in (("direct", "symlink", "hardlink", "dotdot") if kind == "file"
                            else ("folder",)):
                    out.append((name, o, i, how))
    return out


@pytest.mark.parametrize("name,out_opt,in_opt,how", cases())
def test_no_output_writes_an_input(files, tmp_path, name, out_opt, in_opt, how):
    # a private copy of the inputs, so that a failure cannot spoil the other cases
    d = tmp_path / "in"
    shutil.copytree(files, d)
    cmd = {c[0]: c for c in commands(d)}[name]
    _, argv, outs, ins = cmd
    target = Path(ins[in_opt])
    if how == "direct":
        out = target
    elif how == "symlink":
        out = tmp_path / "link"
        out.symlink_to(target)
    elif how == "hardlink":
        out = tmp_path / "hard"
        os.link(target, out)
    elif how == "dotdot":
        (d / "sub").mkdir()
        out = d / "sub" / ".." / target.name
    else:  # a folder output holding the input under one of the output's file names
        folder = tmp_path / "outdir"
        folder.mkdir()
        key = "calibrate --report" if name == "calibrate" else name
        out = folder / FOLDER_FILES[key]
        shutil.copy(target, out)
        if in_opt == "RESULT.json":
            argv = ["report", out]
        else:
            argv = [a if Path(str(a)) != target else out for a in argv]
        target, out = out, folder
    required = {"simulate": "--out", "select": "--out", "plan": "--out", "posestudy": "--out",
                "touches-from-bag": "--out"}
    if required.get(argv[0]) not in (None, out_opt):
        argv = [*argv, required[argv[0]], tmp_path / "free" / "other.out"]
    before = sorted(p.name for p in tmp_path.rglob("*"))
    o = run_cli([*argv, out_opt, out], [target, *ins.values()], max_seconds=20, max_mb=200)
    assert o.code == 2, (o.code, o.err)
    assert "input file" in o.err, o.err
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing written


def test_every_command_with_outputs_is_walked():
    """A new command or output option must be added to ``commands``."""
    from planecal.cli import COMMANDS, build_parser

    walked = {c[1][0] for c in commands(Path("/"))}
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    names = {"--out", "--json", "--true-out", "--model-out", "--export", "--report",
             "--program-out"}
    for cmd in COMMANDS:
        # one entry per output (aliases such as --out/--json write the same file)
        outputs = [set(a.option_strings) & names for a in sub.choices[cmd]._actions]
        outputs = [o for o in outputs if o]
        if cmd in ("demo", "paper"):  # no input files: --out only has to be a folder
            continue
        assert not outputs or cmd in walked, f"{cmd} writes {outputs} but is not walked"
        done: set[str] = set()
        for _name, argv, outs, _ in commands(Path("/")):
            if argv[0] == cmd:
                done |= set(outs)
        left = [o for o in outputs if not o & done]
        assert not left, f"{cmd}: output options {left} are not walked"
