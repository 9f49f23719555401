"""One contract, every method (as scipy's test mixins do): plane NLS, ILM and MAP, and point
NLS and ILM on the same simulated PUMA 560.

- zero cost at the truth: exact data, started at the truth, the misfit is zero;
- noise-free recovery: exact data, started at the nominal model, the truth comes back;
- with noise, every free parameter is within 4 of its reported std of the truth.
"""

from __future__ import annotations

import numpy as np
import pytest

from planecal.core.kinematics import tip_position
from planecal.core.pointmodel import point_free_names, rigid_fit
from planecal.core.problem import PlaneProblem, PointProblem
from planecal.data.pointsim import simulate_points, workspace_poses
from planecal.data.simulate import TouchPlan, simulate, true_robot
from planecal.identification.identify import identify
from planecal.identification.points import identify_points
from planecal.identification.priors import Tolerances, calibrate_with_tolerances

EXACT = TouchPlan(grid=(6, 8), random=12, plane_noise_mm=(0.0, 0.0, 0.0), joint_noise_rad=0.0)
NOISY = TouchPlan(grid=(6, 8), random=12, plane_noise_mm=(0.1, 0.1, 0.1), joint_noise_rad=0.0)
NO_PRIOR = float("inf")


@pytest.fixture(scope="module")
def table3(puma):
    return true_robot(puma, "table3")


def _within_tolerances(puma):
    """The PUMA with errors drawn from the tolerances (a real robot), set-up errors free."""
    rng = np.random.default_rng(11)
    tol = Tolerances()
    err = {}
    for nm in puma.free_names():
        kind = nm.rstrip("0123456789")
        j = int(nm[len(kind):])
        if j == 0 or nm == "gamma1":
            err[nm] = rng.normal(scale=2.0 if kind in ("d", "a") else 2e-3)
        elif kind == "gamma":
            err[nm] = rng.normal(scale=tol.offset_rad)
        elif kind in ("d", "a"):
            err[nm] = rng.normal(scale=tol.tool_mm if j == 6 else tol.length_mm)
        else:
            err[nm] = rng.normal(scale=tol.twist_rad)
    return puma.with_corrections(err)


class PlaneContract:
    """A plane method: ``solve(model, theta, sigma)`` -> Calibration."""

    method = "nls"
    fixed = ("a2",)

    def solve(self, model, theta, sigma):
        return identify(PlaneProblem(model=model, theta=theta, fixed=self.fixed,
                                     plane_sigma=sigma), method="nls")

    def data(self, true, plan, seed):
        sim = simulate(true, plan, np.random.default_rng(seed))
        return sim.theta_read

    def test_zero_cost_at_truth(self, table3):
        theta = self.data(table3, EXACT, 1)
        cal = self.solve(table3, theta, 0.1)
        assert cal.rms_before < 1e-8
        assert cal.rms_after < 1e-8

    def test_noise_free_recovery(self, puma, table3):
        theta = self.data(table3, EXACT, 2)
        cal = self.solve(puma, theta, 0.1)
        assert cal.converged
        err = max(abs(cal.values[nm] - table3.value(nm)) for nm in cal.free)
        assert err < 1e-5, err

    def test_within_4_sigma_with_noise(self, puma, table3):
        theta = self.data(table3, NOISY, 3)
        cal = self.solve(puma, theta, 0.1)
        z = {nm: (cal.values[nm] - table3.value(nm)) / cal.std[nm] for nm in cal.free}
        worst = max(z, key=lambda k: abs(z[k]))
        assert abs(z[worst]) < 4.0, (worst, z[worst])


class TestPlaneNLS(PlaneContract):
    pass


class TestPlaneILM(PlaneContract):
    def solve(self, model, theta, sigma):
        prior = {nm: NO_PRIOR for nm in model.free_names(self.fixed)}
        return identify(PlaneProblem(model=model, theta=theta, fixed=self.fixed,
                                     plane_sigma=sigma, joint_sigma=np.full(6, 1e-6),
                                     prior_std=prior), method="ilm")


class TestPlaneMAP(PlaneContract):
    """MAP with the tolerance prior; the truth is drawn within the tolerances (a real robot),
    and the plane noise is estimated from the touches."""

    fixed = ()

    def solve(self, model, theta, sigma):
        pb = PlaneProblem(model=model, theta=theta)
        return calibrate_with_tolerances(pb, Tolerances()).calibration

    @pytest.fixture
    def table3(self, puma):
        return _within_tolerances(puma)

    def test_noise_free_recovery(self, puma, table3):
        """Exact data: the noise estimate hits its floor, which is said; the robot's 3-D
        geometry comes back far better than the nominal model's (the scale and what the
        touches cannot see rest on the prior, so not exactly)."""
        theta = self.data(table3, EXACT, 2)
        cal = self.solve(puma, theta, None)
        assert cal.rms_after < 0.01
        assert any("reached its floor" in w for w in cal.warnings)
        probe = workspace_poses(table3, 200, np.random.default_rng(5))
        truth = tip_position(table3.params, probe)

        def tip_error(model):
            p = tip_position(model.params, probe)
            R, t = rigid_fit(p, truth)
            return float(np.sqrt(np.mean(np.sum((p @ R.T + t - truth) ** 2, axis=1))))

        assert tip_error(cal.model) < 0.2 * tip_error(puma), (tip_error(cal.model),
                                                              tip_error(puma))


class PointContract(PlaneContract):
    """A point method on 3-D marker points (instrument frame estimated)."""

    fixed = ()

    def data(self, true, plan, seed):
        rng = np.random.default_rng(seed)
        theta = workspace_poses(true, 60, rng)
        noise = 0.0 if plan is EXACT else 0.1
        return simulate_points(true, theta, rng, noise_mm=noise)

    def solve(self, model, sim, sigma):
        return identify_points(PointProblem(model=model, theta=sim.theta_read,
                                            points=sim.points, point_sigma=sigma))

    def test_zero_cost_at_truth(self, table3):
        sim = self.data(table3, EXACT, 1)
        cal = self.solve(table3, sim, 0.1)
        assert cal.rms_after < 1e-8

    def test_noise_free_recovery(self, puma, table3):
        sim = self.data(table3, EXACT, 2)
        cal = self.solve(puma, sim, 0.1)
        assert cal.converged and cal.rms_after < 1e-8
        # the instrument frame is a chart of its own: compare the robot's geometry, which
        # is frame-free, through the marker's positions relative to the robot's base
        p_true = tip_position(table3.params, sim.theta_true)
        p_cal = tip_position(cal.model.params, sim.theta_true)
        c_true, c_cal = p_true - p_true.mean(0), p_cal - p_cal.mean(0)
        d_true = np.linalg.norm(c_true[:, None] - c_true[None], axis=2)
        d_cal = np.linalg.norm(c_cal[:, None] - c_cal[None], axis=2)
        assert np.max(np.abs(d_true - d_cal)) < 1e-5

    def test_within_4_sigma_with_noise(self, puma, table3):
        sim = self.data(table3, NOISY, 3)
        cal = self.solve(puma, sim, 0.1)
        robot = [nm for nm in cal.free if not nm.endswith("0") and nm != "gamma1"
                 and nm != "gamma6"]  # frame and gamma1/gamma6 are charts of the set-up
        z = {nm: (cal.values[nm] - table3.value(nm)) / cal.std[nm] for nm in robot}
        worst = max(z, key=lambda k: abs(z[k]))
        assert abs(z[worst]) < 4.0, (worst, z[worst])


class TestPointNLS(PointContract):
    pass


class TestPointILM(PointContract):
    def solve(self, model, sim, sigma):
        prior = {nm: NO_PRIOR for nm in point_free_names(model)}
        return identify_points(PointProblem(model=model, theta=sim.theta_read,
                                            points=sim.points, point_sigma=sigma,
                                            joint_sigma=np.full(6, 1e-6), prior_std=prior),
                               method="ilm")
