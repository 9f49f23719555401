"""posestudy and montecarlo of a robot description (issue 14 item 1), plan --program of a
description (issue 16 item 2)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from planecal.cli import main
from planecal.data.describesim import robot_side
from planecal.data.io import load_robot
from planecal.data.numik import pose
from planecal.data.planespec import parse_plane_option
from planecal.robot.describe import description_fk
from planecal.studies.descmc import align_branch, description_montecarlo, description_setup

PLANES = ["--plane", "wall: x = 450", "--plane", "floor: z = -100"]


def test_posestudy_of_a_description(tmp_path: Path, capsys) -> None:
    out = tmp_path / "ps"
    assert main(["posestudy", "--robot", "ur5", *PLANES, "--candidates", "300",
                 "--sizes", "30,90,30", "--draws", "20", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "300 candidate poses" in text
    # in the user's terms: UR5's joint2.a as its table has it (issue 22: not "a2 ... 425")
    assert "auto-fix holds: joint2.a" in text and "joint2.a = -425 mm (nominal)" in text
    rows = (out / "posestudy.csv").read_text().splitlines()
    random = [r for r in rows if r.startswith("random,")]
    assert [int(r.split(",")[1]) for r in random] == [30, 60, 90]
    med = [float(r.split(",")[7]) for r in random]
    assert med[0] < med[1] < med[2]  # more poses, larger NAI
    assert (out / "posestudy.png").stat().st_size > 1000


def test_posestudy_description_same_numbers_for_any_jobs(tmp_path: Path) -> None:
    args = ["posestudy", "--robot", "ur5", "--plane", "floor: z = -100", "--candidates",
            "200", "--sizes", "30,60,30", "--draws", "10", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "a"), "--jobs", "1"]) == 0
    assert main([*args, "--out", str(tmp_path / "b"), "--jobs", "2"]) == 0
    assert (tmp_path / "a/posestudy.csv").read_text() == (tmp_path / "b/posestudy.csv").read_text()


def test_posestudy_description_needs_planes(capsys) -> None:
    assert main(["posestudy", "--robot", "ur5", "--out", "x"]) == 2
    assert "give the touch planes" in capsys.readouterr().err


def test_montecarlo_of_a_description(tmp_path: Path, capsys) -> None:
    out = tmp_path / "mc.json"
    assert main(["montecarlo", "--robot", "ur5", *PLANES, "--trials", "12", "--touches",
                 "20", "--jobs", "1", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "true robot per trial = description + random errors" in text
    res = json.loads(out.read_text())["map"]
    assert res["trials"] >= 10
    params = res["parameters"]
    assert {"a2", "a3", "d4", "gamma2"} <= set(params)
    # no branch flips or angle wraps: every error is of the order of the tolerances
    for nm in ("a1", "a2", "a3", "d4", "d5", "alpha1", "alpha2", "beta2"):
        p = params[nm]
        assert abs(p["bias"]) < 3 * p["empirical_std"] + 1e-4, nm
        assert p["empirical_std"] < 0.5 and p["mean_reported_std"] < 0.5, nm
    cover = np.median([p["coverage95"] for p in params.values()])
    assert cover >= 0.8


def test_montecarlo_description_same_numbers_for_any_jobs() -> None:
    nom = load_robot("ur5")
    rng = np.random.default_rng(3)
    side = robot_side(nom, parse_plane_option("floor: z = -100"), 45.0, rng)
    setup = description_setup(nom, (side,), 20, 45.0, rng, methods=("map",))
    a = description_montecarlo(setup, 3, np.random.default_rng(1), jobs=1)
    b = description_montecarlo(setup, 3, np.random.default_rng(1), jobs=2)
    ra, rb = a.summaries["map"].rows, b.summaries["map"].rows
    assert [r.bias for r in ra] == [r.bias for r in rb]


def test_align_branch_turns_a_flipped_frame_back() -> None:
    from planecal.robot.convert import to_identification
    nom = load_robot("ur5")
    model = to_identification(nom, np.array([1.0, 0, 0]), np.array([450.0, 0, 0])).model
    p = np.array(model.params)
    p[1, 0] += np.pi
    p[1, 2:5] *= -1
    p[2, 0] -= np.pi
    flipped = model.with_vector(p.ravel())
    back = align_branch(flipped, model)
    assert np.allclose(back.params, model.params, atol=1e-12)
    # frames 0 and 1 turned together (the perpendicular case, x_0 = x'_1, frame -1 along):
    # rows 0 and 1 keep gamma and negate a, alpha, beta; row 2 gets gamma - pi; plus 2 pi
    perp = to_identification(nom, np.array([0, 0, 1.0]), np.array([0, 0, -100.0])).model
    p = np.array(perp.params)
    p[0:2, 2:5] *= -1
    p[2, 0] -= np.pi
    p[3, 3] += 2 * np.pi
    back = align_branch(perp.with_vector(p.ravel()), perp)
    assert np.allclose(back.params, perp.params, atol=1e-12)


def test_montecarlo_puma_refuses_planes(capsys) -> None:
    assert main(["montecarlo", "--trials", "2", "--plane", "t: z = 0"]) == 2
    assert re.search("for a robot description", capsys.readouterr().err)


@pytest.mark.parametrize("methods", ["map,ilm,nls"])
def test_montecarlo_description_methods(tmp_path: Path, methods: str, capsys) -> None:
    assert main(["montecarlo", "--robot", "ur5", "--plane", "floor: z = -100", "--trials",
                 "3", "--touches", "25", "--jobs", "1", "--methods", methods]) == 0
    text = capsys.readouterr().out
    assert "MAP:" in text and "ILM:" in text and "NLS:" in text


def _tips_of_plan(path: Path) -> dict[str, np.ndarray]:
    tips = {}
    for line in path.read_text().splitlines():
        m = re.match(r"# tip (P\d+) (\w+): (\S+), (\S+), (\S+)$", line)
        if m:
            tips[m.group(1)] = np.array([float(m.group(k)) for k in (3, 4, 5)])
    return tips


def test_plan_program_of_a_description(tmp_path: Path, capsys) -> None:
    desc = load_robot("ur5")
    plan, script, js = tmp_path / "plan.csv", tmp_path / "t.script", tmp_path / "t.json"
    base = ["plan", "--robot", "ur5", *PLANES, "--count", "30", "--candidates", "300",
            "--out", str(plan)]
    assert main([*base, "--program", "urscript", "--program-out", str(script)]) == 0
    text = script.read_text()
    tips = _tips_of_plan(plan)
    normal = {"wall": np.array([-1.0, 0, 0]), "floor": np.array([0, 0, 1.0])}  # robot side
    blocks = text.split("  # --- touch ")[1:]
    assert len(blocks) >= 25
    vec = r"\[([^\]]+)\]"
    for block in blocks:
        name = re.match(r"\d+/\d+ (P\d+)", block).group(1)
        lines = [ln for ln in block.splitlines()  # via and warning lines: test_program.py
                 if "# via" not in ln and "# WARNING" not in ln]
        assert "# approach" in lines[1] and "planecal_guarded(" in lines[2]
        assert f'planecal_record("{name}"' in lines[3] and "movel(" in lines[4]
        q_above = np.array([float(v) for v in re.search(vec, lines[1]).group(1).split(",")])
        q_beyond = np.array([float(v) for v in re.search(vec, lines[2]).group(1).split(",")])
        lab = "wall" if abs(tips[name][0] - 450) < 1e-6 else "floor"
        n = normal[lab]
        above = description_fk(desc, q_above[None])[0]
        beyond = description_fk(desc, q_beyond[None])[0]
        assert np.linalg.norm(above - (tips[name] + 50 * n)) < 0.01
        assert np.linalg.norm(beyond - (tips[name] - 10 * n)) < 0.01
        assert lines[4].split("(")[1].split("]")[0] == lines[1].split("(")[1].split("]")[0]
    # JSON: the same targets, base frame, round trip
    capsys.readouterr()
    js2 = tmp_path / "plan2.csv"
    assert main([*base[:-1], str(js2), "--program", "json", "--program-out", str(js)]) == 0
    doc = json.loads(js.read_text())
    assert doc["frame"] == "base" and "base frame" in doc["units"]["tip_mm"]
    assert json.loads(json.dumps(doc)) == doc
    for t in doc["touches"]:
        tip, n = np.array(t["tip_mm"]), np.array(t["plane_normal"])
        assert np.allclose(n, normal[t["plane"]], atol=1e-12)
        assert np.allclose(np.array(t["approach_vector"]), -n)
        above = description_fk(desc, np.array(t["approach_joints_rad"])[None])[0]
        assert np.linalg.norm(above - (tip + 50 * n)) < 1e-6
        pa, pt = pose(desc, np.array([t["approach_joints_rad"], t["joints_rad"]])).axis
        assert np.allclose(pa, pt, atol=1e-9)  # the probe orientation is kept
        at = description_fk(desc, np.array(t["joints_rad"])[None])[0]
        assert np.linalg.norm(at - tip) < 1e-9
        assert np.allclose(np.degrees(t["joints_rad"]), t["joints_deg"])
