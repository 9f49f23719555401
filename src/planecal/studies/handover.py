"""The paper's experiment as a report a colleague can act on (``planecal demo``, the paper page).

``pipeline_run(exp)`` calibrates the calibration touches of a simulated experiment through
``pipeline.calibrate`` (NLS, ``a2`` fixed, the assumed plane noise, the 20 test touches):
the same fit as ``exp.results["nls"]``, plus what a report shows (the guard's
cross-validation, the predicted tip std, the 3-D view's data). ``tracker_points`` simulates
a laser tracker watching the true robot at random poses inside the joint span the touches
covered (the marker is the true tip, the tracker frame random): the external points that
``calibrate --points`` scores the nominal and the calibrated model against. Units: mm, rad.
"""

from __future__ import annotations

import numpy as np

from planecal.core.problem import Touches
from planecal.data.pointsim import simulate_points
from planecal.identification.pipeline import CalibrationRun, calibrate
from planecal.identification.stages import CalibrationOptions
from planecal.studies.experiment import Experiment

TRACKER_POINTS = 60
"""Simulated tracker points (the paper's Optotrak check used a few dozen)."""

TRACKER_NOISE_MM = 0.02
"""Simulated tracker noise per axis, mm (a laser tracker: 0.001-0.06 mm)."""


def touches_of(exp: Experiment) -> tuple[Touches, Touches]:
    """(calibration, test) touches of ``exp``: the joint readings of its split."""
    theta = exp.simulation.theta_read
    return (Touches(theta=theta[exp.calibration_index], source="calibration touches"),
            Touches(theta=theta[exp.test_index], source="test touches"))


def pipeline_run(exp: Experiment) -> CalibrationRun:
    """``pipeline.calibrate`` of ``exp``'s calibration touches: NLS with the set-up's fixed
    parameters and assumed plane noise, tested on its test touches."""
    setup = exp.setup
    cal, test = touches_of(exp)
    options = CalibrationOptions(method="nls", fixed=setup.fixed,
                                 plane_sigma=setup.plane_sigma)
    return calibrate(setup.nominal, cal, options, test=test)


def tracker_points(exp: Experiment, rng: np.random.Generator, count: int = TRACKER_POINTS,
                   noise_mm: float = TRACKER_NOISE_MM) -> Touches:
    """Simulated tracker measurements of ``exp``'s true robot: joint readings (count, n) rad
    uniform in the calibration touches' joint span (with the set-up's joint noise) and the
    true tip seen in a random tracker frame (count, 3) mm with ``noise_mm`` per axis."""
    theta = exp.simulation.theta_read[exp.calibration_index]
    lo, hi = theta.min(axis=0), theta.max(axis=0)
    poses = rng.uniform(lo, hi, size=(count, theta.shape[1]))
    sim = simulate_points(exp.setup.true, poses, rng, noise_mm=noise_mm,
                          joint_noise_rad=exp.setup.joint_sigma)
    return Touches(theta=sim.theta_read, points=sim.points, source="simulated tracker")
