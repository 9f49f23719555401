"""Issue 14: every command takes every robot. plan -> simulate -> calibrate -> export on
built-in and hand-written descriptions, the planes file, the numerical IK."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from planecal.cli import main
from planecal.data.describesim import ErrorStd, perturb, robot_side, simulate_description
from planecal.data.io import load_robot, read_touches
from planecal.data.numik import pose, random_readings, reach, solve
from planecal.data.planespec import load_planes, parse_plane_option
from planecal.errors import InputError
from planecal.robot.describe import description_fk

IRB120_LIKE = textwrap.dedent("""\
    name: IRB 120-like
    frame: base
    convention: standard_dh
    joints:
      - {theta_offset: 0, d: 290, a: 0, alpha: -90}
      - {theta_offset: -90, d: 0, a: 270, alpha: 0}
      - {theta_offset: 0, d: 0, a: 70, alpha: -90}
      - {theta_offset: 0, d: 302, a: 0, alpha: 90}
      - {theta_offset: 0, d: 0, a: 0, alpha: -90}
      - {theta_offset: 0, d: 72, a: 0, alpha: 0}
    tool: [10, 0, 80]
    joint_limits: [[-165, 165], [-110, 110], [-110, 70], [-160, 160], [-120, 120], [-400, 400]]
    """)


def _aligned_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a - b| per point after the best rigid motion of a onto b (the set-up a plane
    cannot fix)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(u @ vt))
    r = (u @ np.diag([1.0, 1.0, d]) @ vt).T
    return np.linalg.norm((a - ca) @ r.T + cb - b, axis=1)


def _cli(*args: str) -> None:
    assert main([*args, "--quiet"]) == 0


@pytest.mark.parametrize("robot, planes", [
    ("ur5", ["wall: x = 450", "floor: z = -100", "side: y = 400"]),
    ("kuka_kr16", ["wall: x = 1200", "floor: z = 300"]),
    ("motoman_right", ["wall: x = 900", "top: z = 1700"]),  # touched from below
    ("irb120.yaml", ["wall: x = 400", "table: z = 100"]),
])
def test_plan_simulate_calibrate_export(tmp_path: Path, robot: str, planes: list[str]) -> None:
    """Done-when: the export's tip points agree with the simulated truth within 4 sigma
    (the calibration's propagated tip std), up to the set-up a plane cannot see, and better
    than the nominal robot does."""
    if robot.endswith(".yaml"):
        (tmp_path / robot).write_text(IRB120_LIKE)
        robot = str(tmp_path / robot)
    plane_args = [a for p in planes for a in ("--plane", p)]
    plan, touches, true = (str(tmp_path / n) for n in ("plan.csv", "touches.csv", "true.yaml"))
    _cli("plan", "--robot", robot, *plane_args, "--count", "36", "--candidates", "300",
         "--out", plan)
    planned = read_touches(plan)
    assert planned.plane is not None and set(planned.plane) == {p.split(":")[0] for p in planes}
    _cli("simulate", "--robot", robot, *plane_args, "--poses", plan, "--true-out", true,
         "--out", touches, "--plane-noise-mm", "0.02", "--joint-noise-mrad", "0.01")
    export, result = str(tmp_path / "exp.yaml"), str(tmp_path / "result.json")
    _cli("calibrate", "--robot", robot, "--data", touches, "--export", export,
         "--out", result, "--no-guard")
    sigma = json.loads(Path(result).read_text())["predicted_tip_std_mm"]["max"]
    nominal, cal, truth = load_robot(robot), load_robot(export), load_robot(true)
    q = read_touches(touches).theta
    ref = description_fk(truth, q)
    err = _aligned_error(description_fk(cal, q), ref)
    err_nominal = _aligned_error(description_fk(nominal, q), ref)
    assert err.max() < 4 * sigma, (err.max(), sigma)
    assert np.sqrt(np.mean(err**2)) < np.sqrt(np.mean(err_nominal**2))


def test_simulate_description_grid_random_and_noise(tmp_path: Path, capsys) -> None:
    out = tmp_path / "t.csv"
    assert main(["simulate", "--robot", "ur5", "--plane", "wall: x = 450", "--plane",
                 "floor: z = -100", "--random", "5", "--grid", "2x2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "simulated 18 touches" in text and "added noise: tip 0.25 mm" in text
    t = read_touches(out, 6)
    assert t.plane is not None and t.plane.count("wall") == 9 and t.plane.count("floor") == 9


def test_description_needs_planes_and_refuses_table3(tmp_path: Path, capsys) -> None:
    out = str(tmp_path / "t.csv")
    assert main(["simulate", "--robot", "ur5", "--out", out]) == 2
    assert "--planes" in capsys.readouterr().err
    assert main(["simulate", "--robot", "ur5", "--plane", "w: x = 450", "--errors", "table3",
                 "--out", out]) == 2
    assert "table3" in capsys.readouterr().err


def test_planes_file_and_option(tmp_path: Path) -> None:
    f = tmp_path / "planes.yaml"
    f.write_text("- {label: table, z: 150}\n- {label: wall, point: [800, 0, 400], "
                 "normal: [2, 0, 0], region: 300, center: [800, 10, 420]}\n")
    table, wall = load_planes(f)
    assert np.allclose(table.point, [0, 0, 150]) and np.allclose(table.normal, [0, 0, 1])
    assert np.allclose(wall.normal, [1, 0, 0]) and np.allclose(wall.region, [300, 300])
    assert np.allclose(wall.center, [800, 10, 420])
    p = parse_plane_option("t: point 1,2,3 normal 0,1,1")
    assert np.allclose(p.normal, [0, 2**-0.5, 2**-0.5])
    f.write_text("- {label: table, z: 150}\n- {label: wall, normal: [1, 0, 0]}\n")
    with pytest.raises(InputError, match=r"planes.yaml:2: plane 'wall' needs point"):
        load_planes(f)
    f.write_text("- {label: a, z: 1}\n- {label: a, z: 2}\n")
    with pytest.raises(InputError, match="appears twice"):
        load_planes(f)
    with pytest.raises(InputError, match="expected 'LABEL: z = 150'"):
        parse_plane_option("table z 150")


def test_numerical_ik_reaches_targets_within_limits() -> None:
    desc = load_robot("kuka_kr16")
    desc = type(desc)(**{**desc.__dict__, "joint_limits": np.radians(
        [[-170, 170], [-190, 45], [-120, 156], [-185, 185], [-120, 120], [-350, 350]])})
    rng = np.random.default_rng(3)
    q = random_readings(desc, 300, rng)
    target = pose(desc, q)
    qs, ok = reach(desc, target.tip, target.axis, rng)
    assert ok.mean() > 0.95
    got = pose(desc, qs[ok])
    assert np.abs(got.tip - target.tip[ok]).max() < 1e-6
    assert np.abs(got.axis - target.axis[ok]).max() < 1e-8
    lo, hi = desc.joint_limits[:, 0], desc.joint_limits[:, 1]
    assert np.all((qs[ok] >= lo - 1e-12) & (qs[ok] <= hi + 1e-12))
    far = np.array([[5000.0, 0.0, 0.0]])  # out of reach: reported, not faked
    _, ok_far = solve(desc, far, None, np.zeros((1, 6)))
    assert not ok_far[0]


def test_description_simulation_puts_true_tips_on_planes() -> None:
    nominal = load_robot("ur5")
    rng = np.random.default_rng(0)
    true = perturb(nominal, ErrorStd().scaled(5.0), rng)
    planes = [parse_plane_option("wall: x = 450"), parse_plane_option("floor: z = -100")]
    sides = tuple(robot_side(nominal, p, 45.0, rng) for p in planes)
    assert np.allclose(sides[0].inward, [1, 0, 0]) and np.allclose(sides[1].inward, [0, 0, -1])
    sim = simulate_description(true, sides, rng, random=10, tilt_max_deg=45.0)
    tips = description_fk(true, sim.theta_true)
    for side in sides:
        k = np.array(sim.plane) == side.plane.label
        assert np.abs(side.plane.distance(tips[k])).max() < 1e-6
        tilt = np.degrees(np.arccos(np.clip(pose(true, sim.theta_true[k]).axis @ side.inward,
                                            -1, 1)))
        assert tilt.max() <= 45.0 + 1e-6 and tilt.std() > 1.0  # tilt varies
    # the nominal robot misses the planes: the errors are there
    assert np.abs(planes[0].distance(description_fk(nominal, sim.theta_true))).max() > 0.5


def test_select_candidates_csv_auto_fixes_the_scale(tmp_path: Path, capsys) -> None:
    data = tmp_path / "touches.csv"
    _cli("simulate", "--robot", "puma560", "--grid", "4x6", "--random", "12", "--out",
         str(data))
    out = tmp_path / "sel.csv"
    assert main(["select", "--robot", "puma560", "--candidates", str(data), "--count", "30",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "lengths are found only up to a common scale" in text
    assert "(23 free parameters)" in text  # 24 before: the scale was left free


def test_top_level_help_imports_no_command_module() -> None:
    import subprocess
    import sys
    code = ("import sys; from planecal.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in sys.modules if m.startswith('planecal.cli.')"
            " or m in ('scipy', 'matplotlib')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert "Kinematic calibration of serial robots" in out and "Thin:" not in out
    assert out.strip().splitlines()[-1] == "[]"


def test_every_option_help_states_its_default() -> None:
    import argparse

    from planecal.cli import COMMANDS, build_parser
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name in COMMANDS:
        for act in sub.choices[name]._actions:
            if act.default not in (None, False, argparse.SUPPRESS) and act.dest != "help":
                assert "default" in (act.help or ""), (name, act.dest)
    validate = sub.choices["validate"].parse_args(
        ["--robot", "ur5", "--run", "a=x.csv", "--separation", "t=10", "--out", "o.json"])
    assert validate.separation == ["t=10"] and validate.json == "o.json"
    assert sub.choices["demo"].parse_args(["--quiet"]).quiet
    assert sub.choices["observability"].parse_args(
        ["--robot", "ur5", "--data", "d.csv", "--json", "o.json"]).json == "o.json"


def test_outliers_report_says_none_found(tmp_path: Path, capsys) -> None:
    data = tmp_path / "t.csv"
    _cli("simulate", "--robot", "puma560", "--grid", "4x6", "--random", "12", "--seed", "1",
         "--out", str(data))
    assert main(["calibrate", "--robot", "puma560", "--data", str(data), "--fix", "a2",
                 "--plane-noise-mm", "0.25", "--outliers", "report", "--no-guard"]) == 0
    assert "no outliers found" in capsys.readouterr().out
