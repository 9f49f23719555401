"""Touch programmes out of ``planecal plan``: URScript structure, JSON round trip."""

from __future__ import annotations

import contextlib
import io
import json
import re

import numpy as np
import pytest

from planecal.cli import main
from planecal.core.kinematics import chain
from planecal.data.io import load_model, read_touches
from planecal.errors import InputError
from planecal.output.program import (
    JSON_FORMAT,
    ProgramSettings,
    approach_targets,
    program_json,
    urscript,
)

VEC = r"\[([-0-9., e]+)\]"
BLOCK = re.compile(
    r"  # --- touch (\d+)/(\d+) (\S+): tip .*\n"
    rf"  movej\({VEC}, a=JOINT_A, v=JOINT_V\)  # approach.*\n"
    rf"  step_back = planecal_guarded\({VEC}\)  # guarded move.*\n"
    r"  planecal_record\(\"(\S+)\", step_back\)  # record.*\n"
    rf"  movel\({VEC}, a=LINEAR_A, v=RETRACT_V\)  # retract.*\n")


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


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    d = tmp_path_factory.mktemp("plan")
    out, script, js = d / "plan.csv", d / "touches.script", d / "touches.json"
    common = ["plan", "--robot", "puma560", "--candidates", "300", "--count", "30", "--fix",
              "a2", "--region-mm=-400,400,-300,300"]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main([*common, "--out", str(out), "--program", "urscript",
                     "--program-out", str(script)]) == 0
    assert main([*common, "--quiet", "--out", str(d / "plan2.csv"), "--program", "json",
                 "--program-out", str(js)]) == 0
    assert f"wrote {script} (urscript programme" in buf.getvalue()
    return read_touches(out, 6), script.read_text(), json.loads(js.read_text()), buf.getvalue()


def test_urscript_has_approach_guarded_move_record_retract(planned):
    plan, script, _, printed = planned
    s = ProgramSettings()
    assert script.startswith("# planecal touch programme (URScript)")
    header = "\n".join(ln for ln in script.splitlines() if ln.startswith("#"))
    assert "SAFETY" in header and "50 mm above" in header and "5 mm/s" in header
    assert _balanced(script) and script.rstrip().endswith("planecal_touches()")
    blocks = BLOCK.findall(script)
    assert 20 <= len(blocks) <= plan.count == 30  # a few are left out (joint limits)
    left = re.search(r"left out (\d+) touches", printed)
    assert len(blocks) + (int(left.group(1)) if left else 0) == 30
    puma = load_model("puma560")
    row = {p: k for k, p in enumerate(plan.pose)}
    lo, hi = puma.joint_limits.T
    for j, (i, m, name, above, beyond, rec, retract) in enumerate(blocks):
        assert int(i) == j + 1 and int(m) == len(blocks) and name == rec
        qa, qb = _floats(above), _floats(beyond)
        assert np.all((qa >= lo) & (qa <= hi) & (qb >= lo) & (qb <= hi))
        k = row[name]
        np.testing.assert_array_equal(qa, _floats(retract))  # retract to the approach point
        fk = chain(puma.params, np.vstack([plan.theta[k], qa, qb]))
        tip, rot = fk.tip, fk.tip_rotation
        np.testing.assert_allclose(tip[1] - tip[0], [0, 0, s.approach_mm], atol=1e-3)
        np.testing.assert_allclose(tip[2] - tip[0], [0, 0, -s.overshoot_mm], atol=1e-3)
        np.testing.assert_allclose(rot[1], rot[0], atol=1e-5)  # same probe orientation
    assert "tool_contact(direction=get_target_tcp_speed())" in script
    assert "get_actual_joint_positions_history(step_back)" in script


def test_json_round_trips(planned):
    plan, _, doc, _ = planned
    assert doc["format"] == JSON_FORMAT and doc["robot"] == "PUMA 560"
    assert any("SAFETY" in ln for ln in doc["safety"])
    assert 20 <= len(doc["touches"]) <= 30
    theta = np.array([t["joints_rad"] for t in doc["touches"]])
    tips = np.array([t["tip_mm"] for t in doc["touches"]])
    # the JSON plan is the same selection (same seed) as the CSV one, less the left-out
    rows = [plan.pose.index(t["pose"]) for t in doc["touches"]]
    np.testing.assert_allclose(theta, plan.theta[rows], atol=1e-9)
    np.testing.assert_allclose(tips, plan.points[rows], atol=1e-5)
    t0 = doc["touches"][0]
    np.testing.assert_allclose(np.radians(t0["joints_deg"]), t0["joints_rad"])
    assert t0["approach_vector"] == [-0.0, -0.0, -1.0] and t0["plane_normal"] == [0, 0, 1]
    # regenerating from the parsed JSON gives the same text
    qa = np.array([t["approach_joints_rad"] for t in doc["touches"]])
    qb = np.array([t["guarded_end_joints_rad"] for t in doc["touches"]])
    n = np.array([t["plane_normal"] for t in doc["touches"]])
    again = program_json(tuple(t["pose"] for t in doc["touches"]), theta, qa, qb, tips, n,
                         robot=doc["robot"], settings=ProgramSettings(**doc["settings"]))
    assert json.loads(again) == doc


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


def test_program_options_go_together(tmp_path, capsys):
    rc = main(["plan", "--robot", "puma560", "--count", "30", "--out",
               str(tmp_path / "p.csv"), "--program", "json"])
    assert rc == 2 and "--program and --program-out go together" in capsys.readouterr().err
    assert not (tmp_path / "p.csv").exists()
