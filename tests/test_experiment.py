"""Monte Carlo: the reported uncertainties match the empirical ones (reduced trials)."""

from dataclasses import replace

import numpy as np
import pytest

from planecal.data.io import load_model
from planecal.studies.experiment import montecarlo, paper_setup, run_experiment


@pytest.fixture(scope="module")
def setup():
    return paper_setup(load_model("puma560"))


def test_demo_experiment_rms_near_theory(setup):
    exp = run_experiment(setup, np.random.default_rng(3))
    nls = exp.results["nls"]
    P, N = nls.poses, len(nls.free)
    target = setup.plane_sigma * np.sqrt((P - N) / P)
    assert abs(nls.rms_after / target - 1) < 0.2
    # test touches: plane noise plus the prediction variance J Cov J^T of each test pose
    from planecal.identification.identify import plane_jacobian

    J = plane_jacobian(nls.model, exp.simulation.theta_read[exp.test_index], nls.free)
    pred = np.einsum("ij,jk,ik->i", J, nls.covariance, J)
    expected = np.sqrt(setup.plane_sigma**2 + pred.mean())
    assert 0.5 < nls.rms_test / expected < 1.6  # 20 touches: chi2(20)/20 within ~[0.4, 2]
    assert exp.results["ilm"].converged


def test_montecarlo_reduced_is_honest(setup):
    mc = montecarlo(setup, 40, np.random.default_rng(4), jobs=1)
    for meth, s in mc.summaries.items():
        assert s.converged == 40
        # mean of 40 chi-squares: sd sqrt(2 dof / 40), about 2.5% of dof; allow 4 sd
        assert abs(s.chi2_mean / s.chi2_expected - 1) < 4 * np.sqrt(2 / (40 * s.chi2_expected))
        cover = np.array([r.coverage95 for r in s.rows])
        ratio = np.array([r.mean_reported_std / r.empirical_std for r in s.rows])
        assert cover.mean() > 0.9, meth
        assert 0.8 < np.median(ratio) < 1.25, meth


def test_wrong_sigma_is_seen_by_chi2(setup):
    off = replace(setup, assumed_plane_sigma=setup.plane_sigma * 3, methods=("nls",))
    exp = run_experiment(off, np.random.default_rng(5))
    assert "too large" in exp.results["nls"].chi2_verdict


@pytest.mark.slow
def test_montecarlo_500(setup):  # the full study; run with -m slow
    mc = montecarlo(setup, 500, np.random.default_rng(0), jobs=2)
    for s in mc.summaries.values():
        assert all(0.92 <= r.coverage95 <= 0.98 for r in s.rows)
        assert all(abs(r.mean_reported_std / r.empirical_std - 1) < 0.15 for r in s.rows)
        assert abs(s.chi2_mean / s.chi2_expected - 1) < 0.05
