"""What a calibration can claim: std conditional on held parameters, and with their stated
tolerances; predicted tip std."""

from __future__ import annotations

import numpy as np

from planecal.core.problem import Touches
from planecal.data.simulate import TouchPlan, simulate
from planecal.identification.pipeline import calibrate
from planecal.identification.priors import Tolerances
from planecal.identification.stages import CalibrationOptions


def test_std_with_held_covers_a_held_error_within_its_tolerance(puma):
    """gamma4 held at nominal while the truth is 2 tolerances (6 mrad) off: the conditional
    std are far too small for the errors the free parameters take on; the std with the held
    tolerance included cover them."""
    tol = Tolerances()
    true = puma.with_corrections({"gamma4": 2 * tol.offset_rad, "d4": 0.05, "gamma2": 0.002})
    sim = simulate(true, TouchPlan(plane_noise_mm=(0.05, 0.05, 0.05), joint_noise_rad=0.0),
                   np.random.default_rng(3))
    run = calibrate(puma, Touches(theta=sim.theta_read),
                    CalibrationOptions(method="nls", fixed=("a2", "gamma4"), plane_sigma=0.05,
                                       guard=False))
    cal, hs = run.calibration, run.held_sensitivity
    assert hs is not None and hs["held"] == ["a2", "gamma4"]
    z_cond = max(abs(cal.values[n] - true.value(n)) / cal.std[n] for n in cal.free)
    z_held = max(abs(cal.values[n] - true.value(n)) / hs["std"][n] for n in cal.free)
    assert z_cond > 6.0, z_cond  # the held error is absorbed, and the std do not say so
    assert z_held < 4.0, z_held  # the std with the held tolerance do
    assert any("conditional on the held parameters (a2, gamma4)" in nt for nt in run.notes)


def test_predicted_tip_std_shrinks_with_more_touches(puma, true):
    small = simulate(true, TouchPlan(grid=(4, 6), random=6), np.random.default_rng(1))
    large = simulate(true, TouchPlan(grid=(8, 12), random=24), np.random.default_rng(1))
    opts = CalibrationOptions(method="nls", fixed=("a2",), plane_sigma=0.25, guard=False)
    a = calibrate(puma, Touches(theta=small.theta_read), opts).predicted_tip_std
    b = calibrate(puma, Touches(theta=large.theta_read), opts).predicted_tip_std
    assert a is not None and b is not None
    assert 0 < b["mean"] < a["mean"] and b["mean"] <= b["max"]
