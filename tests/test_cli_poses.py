"""End to end: planecal observability, posestudy, select, plan and calibrate --auto-fix."""

import json

import numpy as np
import pytest

from planecal.cli import main
from planecal.data.io import read_touches


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("poses")
    assert main(["simulate", "--robot", "puma560", "--grid", "6x8", "--random", "32",
                 "--seed", "3", "--out", str(d / "t.csv")]) == 0
    return d


def test_observability_report_and_json(data, capsys):
    out_json = data / "obs.json"
    assert main(["observability", "--robot", "puma560", "--data", str(data / "t.csv"),
                 "--fix", "a2", "--json", str(out_json)]) == 0
    out = capsys.readouterr().out
    for text in ("O4 (noise amplification)", "A-optimality", "singular values",
                 "weakest directions", "identifiability: All 23", "predicted std"):
        assert text in out
    res = json.loads(out_json.read_text())
    assert set(res["observability"]) == {"O1", "O2", "O3", "O4", "O5", "A_optimality"}
    assert len(res["singular_values"]) == 23 and res["identifiability"]["ok"]
    std = res["predicted_std_mm_mrad"]["a6"]
    assert std["double_poses"] == pytest.approx(std["std"] / np.sqrt(2))
    assert std["half_poses"] > std["std"]


def test_observability_names_the_scale(data, capsys):
    out_json = data / "obs2.json"
    assert main(["observability", "--robot", "puma560", "--data", str(data / "t.csv"),
                 "--json", str(out_json), "--quiet"]) == 0
    res = json.loads(out_json.read_text())
    assert not res["identifiability"]["ok"]
    assert res["identifiability"]["null_directions"][0]["kind"] == "scale"
    assert "common scale" in res["identifiability"]["message"]


def test_posestudy_writes_png_and_csv(tmp_path, capsys):
    out = tmp_path / "study"
    assert main(["posestudy", "--candidates", "400", "--sizes", "30,90,30", "--draws", "10",
                 "--grid-draws", "1", "--out", str(out)]) == 0
    assert (out / "posestudy.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lines = [ln for ln in (out / "posestudy.csv").read_text().splitlines()
             if not ln.startswith("#")]
    assert lines[0].startswith("kind,size,draws,mean")
    assert sum(ln.startswith("random,") for ln in lines) == 3
    assert any(ln.startswith("grid 8x12") for ln in lines)
    assert "trend NAI(m)" in capsys.readouterr().out


def test_select_from_csv_keeps_candidate_rows(data, tmp_path, capsys):
    sel = tmp_path / "sel.csv"
    assert main(["select", "--robot", "puma560", "--candidates", str(data / "t.csv"),
                 "--count", "40", "--fix", "a2", "--out", str(sel)]) == 0
    cand = read_touches(data / "t.csv", 6)
    chosen = read_touches(sel, 6)
    assert chosen.count == 40
    d = np.abs(chosen.theta[:, None, :] - cand.theta[None, :, :]).max(axis=2)
    assert np.all(d.min(axis=1) < 1e-9)  # every chosen row is a candidate row
    assert np.unique(d.argmin(axis=1)).size == 40
    assert "selected 40 of 80" in capsys.readouterr().out


def test_select_generate_auto_fixes_scale(tmp_path, capsys):
    sel = tmp_path / "gen.csv"
    assert main(["select", "--robot", "puma560", "--generate", "300", "--count", "30",
                 "--index", "O1", "--out", str(sel)]) == 0
    assert "auto-fix holds" in capsys.readouterr().out
    assert read_touches(sel, 6).count == 30


def test_plan_writes_joint_angles_and_tip_points(tmp_path, capsys):
    out = tmp_path / "plan.csv"
    assert main(["plan", "--robot", "puma560", "--candidates", "400", "--count", "30",
                 "--fix", "a2", "--region-mm=-400,400,-300,300", "--out", str(out)]) == 0
    plan = read_touches(out, 6)
    assert plan.count == 30 and plan.pose[0] == "P001"
    assert np.all(np.abs(plan.points[:, 2]) < 1e-9)
    assert np.all(np.abs(plan.points[:, 0]) <= 400) and np.all(np.abs(plan.points[:, 1]) <= 300)
    from planecal.core.kinematics import tip_position
    from planecal.data.io import load_model

    tip = tip_position(load_model("puma560").params, plan.theta)
    np.testing.assert_allclose(tip, plan.points, atol=1e-5)  # the angles touch the points


def test_select_count_too_small_is_a_user_error(data, capsys):
    rc = main(["select", "--robot", "puma560", "--candidates", str(data / "t.csv"),
               "--count", "5", "--fix", "a2", "--out", str(data / "x.csv")])
    assert rc == 2
    assert "--count 5" in capsys.readouterr().err


def test_calibrate_auto_fix(data, capsys):
    out = data / "auto.json"
    assert main(["calibrate", "--robot", "puma560", "--data", str(data / "t.csv"),
                 "--auto-fix", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "auto-fix: fixed" in text and "common scale" in text
    res = json.loads(out.read_text())
    assert len(res["fixed"]) == 1 and res["auto_fix"]
