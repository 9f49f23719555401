"""planecal.identification.priors: groups, prior, the default MAP calibration of descriptions."""

import numpy as np

from planecal.identification.priors import (
    Tolerances,
    log_evidence,
    parameter_group,
    tolerance_prior,
)
from planecal.robot.convert import to_identification
from planecal.robot.load import load_description


def test_groups_of_the_motoman_model():
    desc = load_description("motoman_right")
    m = to_identification(desc, [1.0, 0, 0], [1500.0, 0, 0], towards=np.zeros(3)).model
    assert parameter_group("d0", m) == "setup"
    assert parameter_group("gamma1", m) == "setup"
    assert parameter_group("wall.e", m) == "setup"
    assert parameter_group("gamma3", m) == "offset"
    assert parameter_group("a3", m) == "length"
    assert parameter_group("beta3", m) == "twist"
    assert parameter_group("d7", m) == "tool"
    pr = tolerance_prior(m, ("d0", "gamma3", "a3"), Tolerances(), wide_setup=False)
    assert np.isinf(pr["d0"]) and pr["gamma3"] == 3e-3 and pr["a3"] == 0.1


def test_log_evidence_prefers_the_true_scale():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(400, 5))
    r = J @ rng.normal(0, 2.0, 5) + rng.normal(0, 0.1, 400)
    ev = [log_evidence(J, r, np.full(5, s), 0.1) for s in (0.2, 2.0, 20.0)]
    assert ev[1] > ev[0] and ev[1] > ev[2]
