"""Touch programmes out of ``planecal plan``: URScript structure (UR arms only), JSON round
trip, and the keep-out of the robot's base and of the planes (issue 22 item 4)."""

from __future__ import annotations

import contextlib
import io
import json
import re

import numpy as np
import pytest

from planecal.cli import main
from planecal.core.kinematics import chain
from planecal.data.io import load_model, load_robot, read_touches
from planecal.errors import InputError
from planecal.output.program import (
    JSON_FORMAT,
    ProgramSettings,
    approach_targets,
    check_program_format,
    program_json,
    touch_order,
    urscript,
    urscript_refusal,
)
from planecal.robot.describe import description_fk, description_frames
from planecal.robot.load import description_from_dict

VEC = r"\[([-0-9., e]+)\]"
UR_PLANES = ["--plane", "wall: x = 450", "--plane", "floor: z = -100"]
ROBOT_SIDE = {"wall": (np.array([-1.0, 0, 0]), 450.0), "floor": (np.array([0, 0, 1.0]), -100.0)}
"""label: (unit normal towards the robot, plane offset along the base axis)"""


def _floats(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split(",")])


def _balanced(script: str) -> bool:
    """Every def/thread/while/if block of the URScript is closed by an 'end'."""
    depth = 0
    for line in script.splitlines():
        code = line.split("#")[0].strip()
        if re.match(r"(def|thread|while|if)\b.*:$", code):
            depth += 1
        elif code == "end":
            depth -= 1
            if depth < 0:
                return False
    return depth == 0


def _run(argv) -> str:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main([str(a) for a in argv]) == 0
    return buf.getvalue()


def _tips_of_plan(text: str) -> dict[str, tuple[str, np.ndarray]]:
    out = {}
    for line in text.splitlines():
        m = re.match(r"# tip (P\d+) (\w+): (\S+), (\S+), (\S+)$", line)
        if m:
            out[m.group(1)] = (m.group(2), np.array([float(m.group(k)) for k in (3, 4, 5)]))
    return out


@pytest.fixture(scope="module")
def puma_json(tmp_path_factory):
    d = tmp_path_factory.mktemp("plan")
    out, js = d / "plan.csv", d / "touches.json"
    printed = _run(["plan", "--robot", "puma560", "--candidates", "300", "--count", "30",
                    "--fix", "a2", "--region-mm=-400,400,-300,300", "--out", out,
                    "--program", "json", "--program-out", js])
    return read_touches(out, 6), json.loads(js.read_text()), printed


@pytest.fixture(scope="module")
def ur5_script(tmp_path_factory):
    d = tmp_path_factory.mktemp("ur5")
    out, script = d / "plan.csv", d / "touches.script"
    printed = _run(["plan", "--robot", "ur5", *UR_PLANES, "--count", "30", "--candidates",
                    "300", "--out", out, "--program", "urscript", "--program-out", script])
    return out.read_text(), read_touches(out, 6), script.read_text(), printed


def _blocks(script: str) -> list[dict]:
    """Per touch block: name, via pair (or None), approach, beyond, retract, warning."""
    out = []
    for part in script.split("  # --- touch ")[1:]:
        lines = part.splitlines()
        name = re.match(r"\d+/\d+ (P\d+)", lines[0]).group(1)
        approach = next(ln for ln in lines if "# approach" in ln)
        guarded = next(ln for ln in lines if "planecal_guarded(" in ln)
        retract = next(ln for ln in lines if "# retract" in ln)
        vias = [ln for ln in lines if "# via" in ln]
        rec = next(ln for ln in lines if "planecal_record(" in ln)
        assert f'planecal_record("{name}", step_back)' in rec
        out.append({
            "name": name,
            "via": [_floats(re.search(VEC, ln).group(1)) for ln in vias] or None,
            "above": _floats(re.search(VEC, approach).group(1)),
            "beyond": _floats(re.search(VEC, guarded).group(1)),
            "retract": _floats(re.search(VEC, retract).group(1)),
            "approach_kind": approach.split("(")[0].strip(),
            "warning": any("# WARNING" in ln for ln in lines),
        })
    return out


def _clearance(desc, q: np.ndarray, tip: bool = True) -> float:
    """Smallest clearance (mm) of the origins of frames 2..n (joints 3..n and the flange)
    and (``tip``) the tip before the UR5 planes (x <= 450 wall, z >= -100 floor), computed
    here from the frames."""
    fr = description_frames(desc, np.atleast_2d(q))
    pts = fr[2:, :, :3, 3].reshape(-1, 3)
    if tip:
        pts = np.concatenate([pts, description_fk(desc, q)])
    return float(min((450 - pts[:, 0]).min(), (pts[:, 2] + 100).min()))


def test_urscript_has_approach_guarded_move_record_retract(ur5_script):
    text, plan, script, printed = ur5_script
    desc = load_robot("ur5")
    s = ProgramSettings()
    assert script.startswith("# planecal touch programme (URScript) for robot UR5")
    header = "\n".join(ln for ln in script.splitlines() if ln.startswith("#"))
    assert "SAFETY" in header and "50 mm above" in header and "5 mm/s" in header
    assert "150 mm from the first joint axis" in header and "Not checked" in header
    assert _balanced(script) and script.rstrip().endswith("planecal_touches()")
    blocks = _blocks(script)
    assert [b["name"] for b in blocks] == list(plan.pose)  # every planned touch, in order
    tips = _tips_of_plan(text)
    lo, hi = desc.joint_limits.T
    for b in blocks:
        lab, tip = tips[b["name"]]
        n, _ = ROBOT_SIDE[lab]
        qa, qb = b["above"], b["beyond"]
        assert np.all((qa >= lo) & (qa <= hi) & (qb >= lo) & (qb <= hi))
        np.testing.assert_array_equal(qa, b["retract"])  # retract to the approach point
        above, beyond = description_fk(desc, np.vstack([qa, qb]))
        assert np.linalg.norm(above - (tip + s.approach_mm * n)) < 0.01
        assert np.linalg.norm(beyond - (tip - s.overshoot_mm * n)) < 0.01
    assert "tool_contact(direction=get_target_tcp_speed())" in script
    assert "get_actual_joint_positions_history(step_back)" in script
    assert f"({'urscript'} programme, {plan.count} touches" in printed


def test_plan_keeps_clear_of_the_base_and_the_planes(ur5_script):
    """Every planned tip and approach point >= 150 mm from the first axis (the base z axis
    of the UR5) and >= 20 mm before the other plane; the arm >= 20 mm before both."""
    text, plan, _, _ = ur5_script
    desc = load_robot("ur5")
    tips = _tips_of_plan(text)
    assert len(tips) == plan.count == 30
    for name, (lab, tip) in tips.items():
        n, _ = ROBOT_SIDE[lab]
        for p in (tip, tip + 50 * n):
            assert np.hypot(p[0], p[1]) >= 150 - 1e-6, (name, p)
            other = "floor" if lab == "wall" else "wall"
            assert (450 - p[0] if other == "wall" else p[2] + 100) >= 20 - 1e-6, (name, p)
    assert _clearance(desc, plan.theta, tip=False) >= 20 - 1e-6


def test_moves_between_touches_keep_clear_or_warn(ur5_script):
    """Each move from one approach target to the next, checked here independently: a direct
    joint move keeps 20 mm before both planes at 200 samples, or the block goes through a
    via pair (up along the last normal, across, down along the next) whose joint move keeps
    clear, or it carries a WARNING."""
    text, plan, script, _ = ur5_script
    desc = load_robot("ur5")
    blocks = _blocks(script)
    tips = _tips_of_plan(text)
    s = np.linspace(0, 1, 200)[:, None]
    kinds = set()
    for prev, b in zip(blocks, blocks[1:], strict=False):
        if b["warning"]:
            kinds.add("warning")
            continue
        if b["via"] is None:
            assert b["approach_kind"] == "movej"
            path = prev["above"] + s * (b["above"] - prev["above"])
            kinds.add("joint")
        else:
            up, across = b["via"]
            assert b["approach_kind"] == "movel"
            h = description_fk(desc, up[None])[0] - description_fk(desc, prev["above"][None])[0]
            n_prev, _ = ROBOT_SIDE[tips[prev["name"]][0]]
            assert np.allclose(h / np.linalg.norm(h), n_prev, atol=1e-5)  # straight up (the
            # script writes joints to 1e-6 rad: 1e-3 mm at the tip)
            r = description_frames(desc, np.vstack([up, prev["above"]]))[-1, :, :3, :3]
            np.testing.assert_allclose(r[0], r[1], atol=1e-5)  # orientation kept
            path = up + s * (across - up)
            kinds.add("via")
        assert _clearance(desc, path) >= 20 - 0.5, b["name"]  # 0.5 mm: sampling finer here
    assert "joint" in kinds


def test_json_round_trips(puma_json):
    plan, doc, printed = puma_json
    assert doc["format"] == JSON_FORMAT and doc["robot"] == "PUMA 560"
    assert any("SAFETY" in ln for ln in doc["safety"])
    assert len(doc["touches"]) == plan.count == 30
    theta = np.array([t["joints_rad"] for t in doc["touches"]])
    tips = np.array([t["tip_mm"] for t in doc["touches"]])
    assert [t["pose"] for t in doc["touches"]] == list(plan.pose)
    np.testing.assert_allclose(theta, plan.theta, atol=1e-9)
    np.testing.assert_allclose(tips, plan.points, atol=1e-5)
    t0 = doc["touches"][0]
    np.testing.assert_allclose(np.radians(t0["joints_deg"]), t0["joints_rad"])
    assert t0["approach_vector"] == [-0.0, -0.0, -1.0] and t0["plane_normal"] == [0, 0, 1]
    assert all(set(t) >= {"via_mm", "via_joints_rad", "warning"} for t in doc["touches"])
    # the arm's joint origins (frames 2..5) stay >= 20 mm above the PUMA's plane (frame -1)
    puma = load_model("puma560")
    fk = chain(puma.params, theta)
    assert fk.origins[3:-1, :, 2].min() >= 20 - 1e-6
    # regenerating from the parsed JSON gives the same text (without the moves)
    qa = np.array([t["approach_joints_rad"] for t in doc["touches"]])
    qb = np.array([t["guarded_end_joints_rad"] for t in doc["touches"]])
    n = np.array([t["plane_normal"] for t in doc["touches"]])
    again = json.loads(program_json(tuple(t["pose"] for t in doc["touches"]), theta, qa, qb,
                                    tips, n, robot=doc["robot"],
                                    settings=ProgramSettings(**doc["settings"])))
    for t in doc["touches"]:
        for key in ("via_mm", "via_joints_rad", "warning"):
            t.pop(key)
    doc["safety"] = doc["safety"][:len(again["safety"])]
    assert again == doc


def test_program_errors():
    puma = load_model("puma560")
    theta = np.zeros((1, 6))
    with pytest.raises(InputError, match="6-joint"):
        urscript(("a",), np.zeros((1, 5)), np.zeros((1, 5)), np.zeros((1, 5)),
                 np.zeros((1, 3)), np.array([[0, 0, 1.0]]))
    with pytest.raises(InputError, match="approach_mm"):
        ProgramSettings(approach_mm=0)
    assert not approach_targets(puma, theta, np.array([[0, 0, 1.0]]),
                                ProgramSettings(approach_mm=5e3))[2].any()  # out of reach
    # a label cannot break out of the URScript string
    text = urscript(('x") popup("y',), theta, theta, theta, np.zeros((1, 3)),
                    np.array([[0, 0, 1.0]]))
    assert 'planecal_record("x___popup__y", step_back)' in text


def test_urscript_only_for_universal_robots():
    """URScript is refused for a PUMA, a KUKA, the Motoman and a UR-shaped arm not named
    as a UR; written for the UR5 (by name) and for an arm with ur_description's joints."""
    for name in ("puma560", "puma560_dh", "kuka_kr16", "motoman_right"):
        robot = load_robot(name)
        assert urscript_refusal(robot), name
        with pytest.raises(InputError, match="Use --program json"):
            check_program_format("urscript", robot)
        check_program_format("json", robot)  # JSON is for any robot
    ur5 = load_robot("ur5")
    assert urscript_refusal(ur5) is None
    doc = {"name": "Cobot 6", "frame": "base", "convention": "standard_dh",
           "joints": [{"theta_offset": 0, "d": 89.2, "a": 0, "alpha": 90},
                      {"theta_offset": 0, "d": 0, "a": -425, "alpha": 0},
                      {"theta_offset": 0, "d": 0, "a": -392, "alpha": 0},
                      {"theta_offset": 0, "d": 109.2, "a": 0, "alpha": 90},
                      {"theta_offset": 0, "d": 94.7, "a": 0, "alpha": -90},
                      {"theta_offset": 0, "d": 82.3, "a": 0, "alpha": 0}],
           "tool": [0, 0, 100]}
    clone = description_from_dict(doc, "clone.yaml")
    assert "name" in urscript_refusal(clone)  # the UR structure, but not said to be a UR
    assert urscript_refusal(description_from_dict({**doc, "name": "UR5e cell 3"}, "x")) is None
    names = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
             "wrist_2_joint", "wrist_3_joint")
    named = {**doc, "joints": [{**r, "name": nm} for r, nm in zip(doc["joints"], names,
                                                                  strict=True)]}
    assert urscript_refusal(description_from_dict(named, "x")) is None
    bent = {**doc, "name": "UR5", "joints": [*doc["joints"][:2],
                                             {**doc["joints"][2], "alpha": 30},
                                             *doc["joints"][3:]]}
    assert "axes" in urscript_refusal(description_from_dict(bent, "x"))


def test_urscript_for_a_puma_is_refused_before_any_file(tmp_path, capsys):
    rc = main(["plan", "--robot", "puma560", "--count", "30", "--fix", "a2", "--out",
               str(tmp_path / "p.csv"), "--program", "urscript", "--program-out",
               str(tmp_path / "t.script")])
    err = capsys.readouterr().err
    assert rc == 2 and "'PUMA 560' is not a UR arm" in err and "--program json" in err
    assert list(tmp_path.iterdir()) == []


def test_program_options_go_together(tmp_path, capsys):
    rc = main(["plan", "--robot", "puma560", "--count", "30", "--out",
               str(tmp_path / "p.csv"), "--program", "json"])
    assert rc == 2 and "--program and --program-out go together" in capsys.readouterr().err
    assert not (tmp_path / "p.csv").exists()


def test_touch_order_groups_planes_and_shortens_moves():
    rng = np.random.default_rng(4)
    q = rng.uniform(-3, 3, (40, 6))
    labels = tuple(rng.choice(["a", "b", "c"], 40))
    order = touch_order(q, labels)
    assert sorted(order) == list(range(40))
    seq = [labels[i] for i in order]
    assert sum(seq[k] != seq[k + 1] for k in range(39)) == 2  # plane by plane
    assert list(dict.fromkeys(seq)) == list(dict.fromkeys(labels))
    moves = np.abs(np.diff(q[order], axis=0)).max(axis=1).sum()
    assert moves < np.abs(np.diff(q, axis=0)).max(axis=1).sum()
