"""Open-loop calibration on the real Motoman cube of laser-tracker points (seed section 5.1).

Fitted on 150 of the 212 cube points (seeded split), checked on the other 62. Skips when the
shared data is absent (a user's clone). See examples/motoman_open_loop.py for the full study.
"""

from pathlib import Path

import numpy as np
import pytest

from planecal.core.problem import PointProblem
from planecal.data.io import load_robot, read_touches
from planecal.errors import IdentifiabilityError
from planecal.identification.accuracy import accuracy
from planecal.identification.points import identify_points
from planecal.robot.convert import to_identification

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "motoman"
CUBE = DATA / "leica" / "cube_6x6x6_leica.csv"
pytestmark = pytest.mark.skipif(not CUBE.is_file(),
                                reason=f"real Motoman tracker points not found at {CUBE} "
                                       "(../shared is only present in the development checkout)")
# frozen torso (a1, alpha1, gamma2, d2), fixed tool orientation (marker gamma7, d7, a7; a6),
# ball centre on the T axis (alpha6): the reasons are in examples/motoman_open_loop.py
HELD = ("a1", "alpha1", "gamma2", "d2", "gamma7", "d7", "a7", "alpha6", "a6")


def test_open_loop_fit_predicts_heldout_cube_points_better_than_nominal():
    desc = load_robot("motoman_right")
    model = to_identification(desc, np.array([1.0, 0.0, 0.0]),
                              np.array([1000.0, 0.0, 0.0])).model  # the wall: parallel case
    cube = read_touches(CUBE, desc.n_joints)
    order = np.random.default_rng(0).permutation(cube.count)
    cal, test = np.sort(order[:150]), np.sort(order[150:])

    def problem(fixed):
        return PointProblem(model, cube.theta[cal], cube.points[cal], fixed=fixed,
                            point_sigma=0.02, test_theta=cube.theta[test],
                            test_points=cube.points[test])

    # fixed tool orientation and a ball centre on the T axis: gamma7 is named, not fitted
    with pytest.raises(IdentifiabilityError, match="gamma7"):
        identify_points(problem(()))
    ol = identify_points(problem(HELD))
    assert ol.converged
    assert len(ol.free) == 22
    nominal = accuracy(desc, cube.theta[test], cube.points[test]).rms_mm  # 0.251 mm
    fitted = accuracy(ol.model, cube.theta[test], cube.points[test]).rms_mm  # 0.078 mm
    assert fitted < 0.5 * nominal, (fitted, nominal)
    # with its own tracker frame (no refit on the test points) it stays near the floor
    assert ol.rms_test is not None and ol.rms_test < 0.12  # 0.081 mm
    # the best-determined length (the paper's choice of the scale length) is a3 (614 mm)
    lengths = ("a2", "a3", "a4", "d4", "d5")
    assert min(lengths, key=ol.std.__getitem__) == "a3"
