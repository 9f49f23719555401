"""Convergence from far starts (issue 17): the PUMA with random errors up to 3x seed Table 3.

Every answer is mapped to the parameterisation nearest the nominal model before it is
compared with the truth; a fit that does not fit is reported as a failure, never as a result.
"""

from __future__ import annotations

import numpy as np
import pytest

from planecal.core.kinematics import tip_position
from planecal.core.model import canonical_vector
from planecal.core.problem import PlaneProblem
from planecal.data.simulate import TouchPlan, simulate
from planecal.identification.identify import identify
from planecal.studies.convergence import study, summary


def test_far_starts_reduced(puma):
    """6 seeds at 3x: each converges to the truth within 4 sigma or is reported as failed."""
    trials = study(puma, 3.0, range(6))
    s = summary(trials)
    assert s["converged"] >= 5, trials
    assert all(t.status in ("converged", "failed", "unreachable") for t in trials), trials


def test_equivalent_answer_is_mapped_to_the_nominal_side(puma, true):
    """NLS started at the true robot written the other way round (gamma6 + 180 deg, a6
    negated: the same tips) returns the parameterisation nearest the nominal model."""
    theta = simulate(true, TouchPlan(plane_noise_mm=(0.0, 0.0, 0.0), joint_noise_rad=0.0),
                     np.random.default_rng(1)).theta_read
    flipped = true.vector.copy()
    g6, a6 = true.index("gamma6"), true.index("a6")
    flipped[g6] += np.pi
    flipped[a6] = -flipped[a6]
    assert np.allclose(tip_position(true.with_vector(flipped).params, theta),
                       tip_position(true.params, theta), atol=1e-9)
    pb = PlaneProblem(model=puma.with_values({"a2": true.value("a2")}), theta=theta,
                      fixed=("a2",))
    cal = identify(pb, start=flipped)
    assert cal.values["gamma6"] == pytest.approx(true.value("gamma6"), abs=1e-6)
    assert cal.values["a6"] == pytest.approx(true.value("a6"), abs=1e-6)
    vec, sign = canonical_vector(puma, flipped)
    assert np.allclose(vec, true.vector) and sign[a6] == -1


@pytest.mark.slow
@pytest.mark.parametrize("scale", [1.0, 2.0, 3.0])
def test_far_starts_80_seeds(puma, scale):
    """The issue's criterion: at least 98% of the reachable trials converge to the truth."""
    s = summary(study(puma, scale, range(80)))
    assert s["converged_fraction"] >= 0.98, s
