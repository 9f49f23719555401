"""Assembly (robot + touches -> problem) and cross-validation (held-out touches, the guard)."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import touches_by_newton
from planecal.core.problem import Touches
from planecal.errors import InputError
from planecal.identification.assemble import assemble, frozen_joints
from planecal.identification.crossval import guard, heldout_rms, kfold_heldout
from planecal.identification.stages import CalibrationOptions, fit_touches


def _theta0(rng, k):
    return np.column_stack([rng.uniform(-2.4, -0.8, k), rng.uniform(-0.5, 0.5, k) + np.pi,
                            rng.uniform(-1, 1, k), rng.uniform(-2, 2, k),
                            rng.uniform(-1.5, 1.5, k), rng.uniform(-3, 3, k)])


@pytest.fixture(scope="module")
def two_planes(puma, true):
    """Exact touches of the true robot on p_z = 0 and on a plane 80 mm nearer the robot."""
    rng = np.random.default_rng(4)
    ref = touches_by_newton(true.params, _theta0(rng, 150))[:60]
    shifted = true.params.copy()
    shifted[0, 1] -= 80.0  # frame -1 moved along its z: the plane p_z = 80 in frame -1
    high = touches_by_newton(shifted, _theta0(rng, 150))[:60]
    theta = np.vstack([ref, high])
    return Touches(theta=theta, plane=("low",) * len(ref) + ("high",) * len(high),
                   lines=tuple(range(2, len(theta) + 2)), source="two.csv")


def test_assemble_labels_plane_of_and_parallel_hint(puma, two_planes):
    asm = assemble(puma, two_planes, fixed=("a2",))
    assert asm.labels == ("low", "high")
    assert asm.problem.plane_of.tolist() == [0] * 60 + [1] * 60
    assert [sp.label for sp in asm.problem.planes] == ["high"]
    ref = assemble(puma, two_planes, fixed=("a2",), reference="high")
    assert ref.labels == ("high", "low")


def test_assemble_separation_is_checked_against_the_nominal_model(puma, two_planes):
    asm = assemble(puma, two_planes, fixed=("a2",), parallel=("high",))
    e = asm.problem.planes[0].offset
    assert 50 < e < 100  # the nominal model's own estimate of the true 80 mm
    given = round(e + 5.0)
    ok = assemble(puma, two_planes, parallel=("high",), separations={"high": given})
    assert ok.problem.planes[0].offset_known == given
    with pytest.raises(InputError, match=f"the sign is wrong: give high={given:g}"):
        assemble(puma, two_planes, parallel=("high",), separations={"high": -given})
    with pytest.raises(InputError, match="check the plane label and the value"):
        assemble(puma, two_planes, parallel=("high",), separations={"high": 3 * e})
    with pytest.raises(InputError, match="needs a parallel plane"):
        assemble(puma, two_planes, separations={"high": 80.0})


def test_frozen_joint_is_detected_and_its_row_held(puma, two_planes):
    th = two_planes.theta.copy()
    th[:, 3] = 0.3  # joint 4 never moves
    assert frozen_joints(th, 0.05) == (4,)
    asm = assemble(puma, Touches(theta=th, plane=two_planes.plane), fixed=("a2",))
    assert asm.frozen_joints == (4,) and asm.held
    assert not set(asm.held) & set(asm.problem.free)


def test_heldout_rms_is_free_of_the_plane_poses(puma, true, two_planes):
    """Held-out planes are refitted: moving the whole robot (frame -1) changes nothing."""
    rms, per = heldout_rms(true, two_planes.theta, two_planes.plane)
    assert rms < 1e-8 and set(per) == {"low", "high"}
    moved = true.with_corrections({"d0": 30.0, "alpha0": 0.2, "gamma0": 0.5})
    assert heldout_rms(moved, two_planes.theta, two_planes.plane)[0] < 1e-8
    assert heldout_rms(puma, two_planes.theta, two_planes.plane)[0] > 1.0


def test_kfold_uses_the_generator_it_is_given(puma, two_planes):
    opts = CalibrationOptions(method="nls", fixed=("a2",), guard=False)
    a = kfold_heldout(puma, two_planes, opts, 4, np.random.default_rng(1))
    b = kfold_heldout(puma, two_planes, opts, 4, np.random.default_rng(1))
    assert a == b
    nominal, calibrated = a
    assert calibrated < 1e-6 < nominal  # exact touches: the calibration predicts them


def test_guard_keeps_a_calibration_that_predicts_better(puma, two_planes):
    opts = CalibrationOptions(method="nls", fixed=("a2",))
    verdict, use = guard(puma, two_planes, opts)
    assert verdict.action == "kept" and use is opts
    assert verdict.calibrated_rms < verdict.nominal_rms


def test_fit_touches_is_the_stages_of_calibrate(puma, two_planes):
    fit = fit_touches(puma, two_planes, CalibrationOptions(fixed=("a2",)))
    assert fit.calibration.method == "nls"  # 'auto' on an identification model
    assert fit.calibration.rms_after < 1e-8
