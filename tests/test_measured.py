"""RESULT.json ``accuracy``: the nominal and calibrated robot against external points, the
touched span, and ``calibrate --points`` (its bad inputs: one line, exit 2)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from planecal.cli import main
from planecal.core.problem import Touches
from planecal.data.io import load_model, write_touches
from planecal.data.pointsim import simulate_points
from planecal.data.simulate import TouchPlan, simulate, true_robot
from planecal.identification.accuracy import accuracy
from planecal.identification.pipeline import calibrate
from planecal.identification.stages import CalibrationOptions
from planecal.identification.trust import outside_span_mask, touched_span
from planecal.output.measured import accuracy_dict


@pytest.fixture(scope="module")
def case():
    puma = load_model("puma560")
    true = true_robot(puma, "table3")
    rng = np.random.default_rng(8)
    sim = simulate(true, TouchPlan(grid=(4, 6), random=16), rng, nominal=puma)
    run = calibrate(puma, Touches(theta=sim.theta_read),
                    CalibrationOptions(fixed=("a2",), plane_sigma=0.25, guard=False))
    lo, hi = sim.theta_read.min(axis=0), sim.theta_read.max(axis=0)
    inside = rng.uniform(lo, hi, size=(30, 6))
    pts = simulate_points(true, inside, rng, noise_mm=0.02)
    return puma, true, sim, run, Touches(theta=pts.theta_read, points=pts.points)


def test_accuracy_dict_scores_both_models_as_planecal_accuracy_does(case):
    puma, _, _, run, points = case
    acc = accuracy_dict(run, points, ["tracker.csv"])
    direct = accuracy(run.calibration.model, points.theta, points.points)
    assert acc["calibrated"]["rms_mm"] == pytest.approx(direct.rms_mm, rel=1e-12)
    assert acc["nominal"]["rms_mm"] == pytest.approx(
        accuracy(puma, points.theta, points.points).rms_mm, rel=1e-12)
    errors = np.array(acc["calibrated"]["errors_mm"])
    assert errors.shape == (30,)
    assert np.sqrt(np.mean(errors**2)) == pytest.approx(direct.rms_mm, abs=1e-5)
    assert acc["calibrated"]["rms_mm"] < 0.2 * acc["nominal"]["rms_mm"]  # Table 3 errors
    assert acc["points"] == ["tracker.csv"] and acc["count"] == 30
    assert acc["touched_span"]["points_outside"] == 0
    assert acc["model_used"] == "calibrated" and acc["used_by_calibration"] is False


def test_points_outside_the_touched_span_are_counted(case):
    _, true, sim, run, points = case
    far = points.theta.copy()
    far[:4, 1] = sim.theta_read[:, 1].max() + np.radians(5.0)  # joint 2 beyond its range
    moved = simulate_points(true, far, np.random.default_rng(1), noise_mm=0.02)
    acc = accuracy_dict(run, Touches(theta=moved.theta_read, points=moved.points))
    span = acc["touched_span"]
    assert span["points_outside"] == 4 and span["joints_outside"] == ["q2"]
    assert span["outside_index"] == [0, 1, 2, 3]
    span = touched_span(sim.theta_read, tuple(f"q{k + 1}" for k in range(6)))
    edge = np.radians([span["min_deg"]])
    assert outside_span_mask(edge, span).sum() == 0  # the edge is inside


def test_calibrate_points_refuses_files_without_xyz(case, tmp_path, capsys):
    _, _, sim, _, points = case
    data = tmp_path / "touches.csv"
    write_touches(data, Touches(theta=sim.theta_read))
    tracker = tmp_path / "tracker.csv"
    write_touches(tracker, points)
    base = ["calibrate", "--robot", "puma560", "--data", str(data), "--fix", "a2",
            "--plane-noise-mm", "0.25", "--no-guard", "--quiet"]
    assert main([*base, "--points", str(data)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no x,y,z columns" in err[0] and err[0].startswith("planecal: ")
    assert main([*base, "--points", str(tracker), "--out", str(tracker)]) == 2  # an input
    capsys.readouterr()
    assert main(["calibrate", "--robot", "puma560", "--data", str(tracker), "--points",
                 str(tracker), "--quiet"]) == 2
    assert "point model" in capsys.readouterr().err
    out = tmp_path / "r.json"
    assert main([*base, "--points", str(tracker), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["accuracy"]["count"] == 30
    assert doc["accuracy"]["files"][0]["path"] == str(tracker)
    assert len(doc["accuracy"]["files"][0]["sha256"]) == 64
