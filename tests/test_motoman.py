"""Real data: plane touches of a Yaskawa Motoman arm (shared/data/motoman, see its README).

Calibrated on the grid and spin sets of run 1; validated on run 2 and by leaving one plane
out. A user's clone has no ../shared: then these tests skip.
"""

from pathlib import Path

import numpy as np
import pytest

from planecal.data.io import merge_touches, read_touches
from planecal.identification.crossval import heldout_rms, validate
from planecal.identification.stages import CalibrationOptions, fit_touches
from planecal.robot.load import load_description

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "motoman"
pytestmark = pytest.mark.skipif(not DATA.is_dir(),
                                reason=f"real Motoman data not found at {DATA} (../shared is "
                                       "only present in the development checkout)")
PLANES = ("wall", "table_high", "table_low")


def _run(k: int):
    files = [DATA / f"{p}_{kind}_run{k}.csv" for p in PLANES for kind in ("grid", "spin")]
    return merge_touches([read_touches(f, 7) for f in files])


@pytest.fixture(scope="module")
def runs():
    return {"run1": _run(1), "run2": _run(2)}


@pytest.fixture(scope="module")
def desc():
    return load_description("motoman_right")


OPTS = CalibrationOptions(auto_fix=True, reference="wall")


def test_calibration_of_run1(desc, runs):
    fit = fit_touches(desc, runs["run1"], OPTS)
    cal = fit.calibration
    assert cal.converged
    assert fit.assembled.frozen_joints == (1,)  # the torso never moves
    assert "gamma1" in fit.problem.fixed
    assert "gamma7" in fit.auto_fixed  # the ball centre is on the T axis
    assert cal.rms_after < 0.5 * cal.rms_before
    assert set(cal.rms_per_plane) == {"reference", "table_high", "table_low"}


def test_heldout_not_worse_than_nominal(desc, runs):
    splits = validate(desc, {"run1": runs["run1"], "run2": runs["run2"]}, OPTS)
    names = {s.name for s in splits}
    assert {"run1 -> run2", "run1: leave out wall", "run1: leave out table_high",
            "run1: leave out table_low"} <= names
    for s in splits:
        assert s.error is None, (s.name, s.error)
        assert s.calibrated_rms <= s.nominal_rms, s.name


def test_heldout_rms_refits_only_the_planes(desc, runs):
    fit = fit_touches(desc, runs["run1"], OPTS)
    rms, per = heldout_rms(fit.calibration.model, runs["run2"].theta, runs["run2"].plane)
    assert set(per) == set(PLANES)
    assert rms == pytest.approx(np.sqrt(np.mean([v**2 for v in per.values()])), rel=0.2)
