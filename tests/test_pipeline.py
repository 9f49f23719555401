"""The one pipeline: `planecal calibrate` and `planecal.calibrate(...)` give the same numbers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from planecal.cli import main
from planecal.core.problem import Touches
from planecal.data.io import read_touches, write_touches
from planecal.data.simulate import TouchPlan, simulate
from planecal.identification.pipeline import calibrate
from planecal.identification.stages import CalibrationOptions
from planecal.output.report import run_result_dict

KEYS = ("parameters", "corrections", "std", "std_mrad", "rms_before_mm", "rms_after_mm",
        "chi2", "chi2_expected", "condition_number", "noise_amplification_index",
        "observability", "guard", "predicted_tip_std_mm", "warnings", "fixed")


@pytest.mark.parametrize("method", ["nls", "ilm"])
def test_cli_and_api_agree_on_the_demo_setup(puma, true, tmp_path, method):
    sim = simulate(true, TouchPlan(), np.random.default_rng(1))
    path = tmp_path / "touches.csv"
    write_touches(path, Touches(theta=sim.theta_read))
    out = tmp_path / "r.json"
    extra = ["--joint-noise-mrad", "0.1", "--prior-std", "inf,inf"] if method == "ilm" else []
    assert main(["calibrate", "--robot", "puma560", "--data", str(path), "--fix", "a2",
                 "--plane-noise-mm", "0.25", "--method", method, *extra, "--out", str(out),
                 "--quiet"]) == 0
    cli = json.loads(out.read_text())
    opts = CalibrationOptions(method=method, fixed=("a2",), plane_sigma=0.25,
                              **({"joint_sigma": np.full(6, 1e-4),
                                  "prior_default": (np.inf, np.inf)} if method == "ilm" else {}))
    api = json.loads(json.dumps(run_result_dict(calibrate(puma, read_touches(path, 6), opts))))
    for key in KEYS:
        assert api[key] == cli[key], key
